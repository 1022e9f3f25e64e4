// What a finished run leaves in its folder: per frame an EXR (with the variant's parameters as
// attributes) and a PNG preview, one contact sheet of the variants, and report.json (its schema:
// docs/farm.md).
#pragma once

#include <string>
#include <vector>

#include "core/job.h"
#include "master/farm.h"

namespace solidfarm {

/// The report's schema version: bumped on any change a reader would notice.
inline constexpr int kReportVersion = 1;

/// Columns of the contact sheet: 3 when the count is a multiple of 3 (the paper's 3 x 3 sheets),
/// else ceil(sqrt(count)).
int contact_sheet_columns(std::size_t count);

/// Writes DIR/<variant>.exr and .png per frame and DIR/contact_sheet.png; returns their paths.
std::vector<std::string> write_images(const Job& job, const FarmRun& run,
                                      const Dispatcher& dispatcher, const std::string& dir);

/// Writes DIR/report.json and returns its path.
std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir);

}  // namespace solidfarm
