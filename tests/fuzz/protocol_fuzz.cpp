// libFuzzer target: the one decoder (core/protocol/protocol.h) on any bytes. It must never crash, read out
// of bounds or throw; whatever it accepts must encode and decode back to the same bytes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "core/protocol/protocol.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace solidfarm;
  std::string error;
  const std::optional<Message> message =
      decode(std::string_view(reinterpret_cast<const char*>(data), size), error);
  if (!message) {
    if (error.empty()) std::abort();  // every refusal says why
    return 0;
  }
  // The wire may spell a value in more bytes than the encoder would, so compare from the
  // encoder's own spelling: encode . decode is the identity on it.
  const std::string once = encode(*message);
  std::string again_error;
  const std::optional<Message> again = decode(once, again_error);
  if (!again || encode(*again) != once) std::abort();
  return 0;
}
