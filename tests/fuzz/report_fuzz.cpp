// libFuzzer target: the report's reading of report.json (master/report.h), which `report DIR` may
// be handed from another machine. On any JSON, check_report refuses (std::runtime_error) or
// passes, and report_markdown and report_csv never crash, read out of bounds or throw, whatever
// members are missing or of another type: missing figures read as n/a.
#include <cstddef>
#include <cstdint>
#include <stdexcept>

#include "master/report.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace solidfarm;
  const ReportJson report = ReportJson::parse(data, data + size, nullptr,
                                              /*allow_exceptions=*/false);
  if (report.is_discarded()) return 0;
  try {
    check_report(report, "fuzz.json");
  } catch (const std::runtime_error&) {
    // The check's one way of saying no; the tables below must hold up either way.
  }
  (void)report_markdown(report);
  (void)report_csv(report);
  return 0;
}
