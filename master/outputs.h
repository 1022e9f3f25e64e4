// What a finished run leaves in its folder: per frame an EXR (with the variant's parameters as
// attributes) and a PNG preview, one contact sheet of the variants, and the report: report.json,
// report.md, report.csv, maps/ and the charts (schema and contents: docs/report.md).
#pragma once

#include <string>
#include <vector>

#include "core/job/job.h"
#include "master/farm.h"
#include "master/report.h"

namespace solidfarm {

/// The report's schema version: bumped on any change a reader would notice. Members added for the
/// report issue (timing, accuracy, energy, maps) leave every version-1 member as it was, so a
/// version-1 reader reads them unchanged.
inline constexpr int kReportVersion = 1;

/// Columns of the contact sheet: 3 when the count is a multiple of 3 (the paper's 3 x 3 sheets),
/// else ceil(sqrt(count)).
int contact_sheet_columns(std::size_t count);

/// Writes DIR/<variant>.exr and .png per frame and DIR/contact_sheet.png; returns their paths.
std::vector<std::string> write_images(const Job& job, const FarmRun& run,
                                      const Dispatcher& dispatcher, const std::string& dir);

/// Writes DIR/report.json and what derives from it (report.md, report.csv, maps/, the charts);
/// returns the path of report.json.
std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir);
/// The same; with `charts` false, no charts are drawn (report.md then lists none).
std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir, bool charts);
/// The same with report.json's "energy" given: energy_targets(job), which depends on the job
/// alone, computed beforehand (beside the images: finish_job).
std::string write_report(const Job& job, const FarmRun& run, const Dispatcher& dispatcher,
                         const std::string& endpoint, const std::string& dir, bool charts,
                         ReportJson energy);

/// `solidfarm-master report DIR...`: rebuilds each finished run's report from its report.json and
/// images; with several folders, also puts them side by side in `out` (comparison.md, .csv, .json
/// and charts). Returns the files a reader opens first.
std::vector<std::string> report_runs(const std::vector<std::string>& dirs, const std::string& out);

}  // namespace solidfarm
