# The job file: parsing, validation, defaults.
add_library(core_job job.cpp)
target_link_libraries(core_job PUBLIC core_headers PRIVATE tomlplusplus::tomlplusplus)
