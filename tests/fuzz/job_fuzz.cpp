// libFuzzer target: the job-file parser (core/job/job.h) on any text. It must never crash, read out of
// bounds or throw anything but a JobError; a job it accepts must parse again from its own source.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "core/job/job.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace solidfarm;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const Job job = parse_job(text, "fuzz.toml");
    if (job.source != text) std::abort();
    const Job again = parse_job(job.source, "fuzz.toml");
    if (again.variants.size() != job.variants.size() || again.width != job.width) std::abort();
  } catch (const JobError&) {
    // The parser's one way of saying no.
  }
  return 0;
}
