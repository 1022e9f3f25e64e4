// libFuzzer target: the one decoder (core/protocol/protocol.h) on any bytes, as a frame of messages.
// It must never crash, read out of bounds or throw; whatever it accepts must encode and decode back
// to the same bytes, one message at a time and as the frame they make together.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "core/protocol/protocol.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace solidfarm;
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  std::vector<FramedMessage> messages;
  std::string error;
  if (!decode_frame(bytes, messages, error)) {
    if (error.empty() || !messages.empty()) std::abort();  // every refusal says why, and is whole
    return 0;
  }
  if (messages.empty() || messages.size() > kMaxMessagesPerFrame) std::abort();
  std::size_t at = 0;
  std::string frame;
  std::size_t kept = 0;
  for (const FramedMessage& m : messages) {
    // The pieces are the frame, in order, with nothing left out.
    if (m.bytes.data() != bytes.data() + at) std::abort();
    at += m.bytes.size();
    std::string one_error;
    if (decode(m.bytes, one_error).has_value() != m.message.has_value()) std::abort();
    if (!m.message) {
      if (m.error.empty()) std::abort();
      continue;
    }
    // The wire may spell a value in more bytes than the encoder would, so compare from the
    // encoder's own spelling: encode . decode is the identity on it.
    const std::string once = encode(*m.message);
    std::string again_error;
    const std::optional<Message> again = decode(once, again_error);
    if (!again || encode(*again) != once) std::abort();
    frame += once;
    ++kept;
  }
  if (at != size) std::abort();
  if (kept > 0) {
    std::vector<FramedMessage> again;
    if (!decode_frame(frame, again, error) || again.size() != kept) std::abort();
  }
  return 0;
}
