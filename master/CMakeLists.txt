# The master's parts as a library: the executable and the farm benchmark run the same code. The
# service's queue is a room of its own (service/), beside the farm's poll loop (farm.*).
add_library(solidfarm_master_parts STATIC
  farm.cpp dispatcher.cpp checkpoint.cpp local_workers.cpp progress.cpp images.cpp report.cpp
  service/queue.cpp service/service.cpp service/client.cpp)
target_link_libraries(solidfarm_master_parts
  PUBLIC core core_curve PRIVATE nlohmann_json::nlohmann_json SQLite::SQLite3 PkgConfig::xxhash)
target_compile_definitions(solidfarm_master_parts
  PRIVATE SOLIDFARM_CHARTS_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/charts.py")

add_executable(solidfarm-master main.cpp)
target_link_libraries(solidfarm-master PRIVATE solidfarm_master_parts CLI11::CLI11
  nlohmann_json::nlohmann_json)
