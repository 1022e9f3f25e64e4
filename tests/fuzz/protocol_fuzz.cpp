// libFuzzer target: the one decoder (core/protocol/protocol.h) on any bytes, as a frame of messages.
// It must never crash, read out of bounds or throw; the frame's pieces must be the frame, in order;
// whatever it accepts must encode and decode back to the same bytes, one message at a time and as
// the frame they make together.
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
  std::vector<std::string_view> messages;
  std::string error;
  if (!split_frame(bytes, messages, error)) {
    if (error.empty() || !messages.empty()) std::abort();  // every refusal says why, and is whole
    return 0;
  }
  if (messages.empty() || messages.size() > kMaxMessagesPerFrame) std::abort();
  std::size_t at = 0;
  std::vector<std::string> kept;
  for (const std::string_view m : messages) {
    if (m.data() != bytes.data() + at || m.empty()) std::abort();
    at += m.size();
    const std::optional<Message> message = decode(m, error);
    if (!message) {
      if (error.empty()) std::abort();
      continue;
    }
    // The wire may spell a value in more bytes than the encoder would, so compare from the
    // encoder's own spelling: encode . decode is the identity on it.
    const std::string once = encode(*message);
    const std::optional<Message> again = decode(once, error);
    if (!again || encode(*again) != once) std::abort();
    kept.push_back(once);
  }
  if (at != size) std::abort();
  if (!kept.empty()) {
    // What decoded goes back in frames (pack_frames) that split into the same messages.
    std::size_t count = 0;
    for (const std::string& frame : pack_frames(kept)) {
      if (!split_frame(frame, messages, error)) std::abort();
      for (const std::string_view m : messages)
        if (m != kept[count++]) std::abort();
    }
    if (count != kept.size()) std::abort();
  }
  return 0;
}
