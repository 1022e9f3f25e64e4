# Google Benchmark programs: built with everything else, run by hand (figures go into the notes).
# solidfarm_bench(NAME LIBRARY...)
function(solidfarm_bench name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} benchmark::benchmark benchmark::benchmark_main)
endfunction()

solidfarm_bench(noise_bench core_texture)
solidfarm_bench(quadrature_bench core_quadrature core_texture)
solidfarm_bench(render_bench core)
target_compile_definitions(render_bench PRIVATE SOLIDFARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The farm against one process, and the master's own cost per tile (figures in docs/farm.md).
solidfarm_bench(farm_bench solidfarm_master_parts nlohmann_json::nlohmann_json)
target_compile_definitions(farm_bench PRIVATE
  SOLIDFARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  SOLIDFARM_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
add_dependencies(farm_bench solidfarm-master solidfarm-worker)
