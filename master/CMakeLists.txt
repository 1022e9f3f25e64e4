# The master's parts as a library: the executable and the farm benchmark run the same code.
add_library(solidfarm_master_parts STATIC
  farm.cpp dispatcher.cpp local_workers.cpp progress.cpp images.cpp report.cpp)
target_link_libraries(solidfarm_master_parts PUBLIC core PRIVATE nlohmann_json::nlohmann_json)

add_executable(solidfarm-master main.cpp)
target_link_libraries(solidfarm-master PRIVATE solidfarm_master_parts CLI11::CLI11)

# The farm against one process, and the master's own cost per tile (figures in docs/farm.md).
if(SOLIDFARM_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_executable(farm_bench farm_bench.cpp)
  target_link_libraries(farm_bench PRIVATE
    solidfarm_master_parts nlohmann_json::nlohmann_json benchmark::benchmark
    benchmark::benchmark_main)
  target_compile_definitions(farm_bench PRIVATE
    SOLIDFARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    SOLIDFARM_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  add_dependencies(farm_bench solidfarm-master solidfarm-worker)
endif()
