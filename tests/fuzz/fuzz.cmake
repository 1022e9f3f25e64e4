# The fuzz targets inside the main build (included from the top-level CMakeLists.txt): this folder
# is configured as its own project with clang++ (libFuzzer), built with everything else, and each
# target runs for a bounded time as a test, from the committed seeds.
find_program(SOLIDFARM_CLANGXX NAMES clang++ clang++-14)
if(NOT SOLIDFARM_CLANGXX)
  message(WARNING "no clang++: the libFuzzer targets are not built (install clang and "
                  "libclang-rt-14-dev, .ci/install-deps.sh)")
  return()
endif()

include(ExternalProject)
set(SOLIDFARM_FUZZ_BIN "${CMAKE_BINARY_DIR}/fuzz")
ExternalProject_Add(solidfarm_fuzz
  SOURCE_DIR "${PROJECT_SOURCE_DIR}/tests/fuzz"
  BINARY_DIR "${SOLIDFARM_FUZZ_BIN}"
  CMAKE_GENERATOR Ninja
  CMAKE_ARGS -DCMAKE_CXX_COMPILER=${SOLIDFARM_CLANGXX} -DCMAKE_BUILD_TYPE=RelWithDebInfo
             -DSOLIDFARM_ARCH=${SOLIDFARM_ARCH} -DSOLIDFARM_MAIN_BUILD=${CMAKE_BINARY_DIR}
  DEPENDS core_render core_texture core_quadrature core_protocol core_curve solidfarm_master_parts
  BUILD_ALWAYS ON
  INSTALL_COMMAND "")

# Seconds each target runs in the suite; longer by hand (tests/fuzz/CMakeLists.txt says how).
set(SOLIDFARM_FUZZ_SECONDS 20 CACHE STRING "how long each fuzz test runs")
foreach(target protocol job report)
  set(work "${SOLIDFARM_FUZZ_BIN}/work-${target}")
  # New inputs go to the work folder (the first); the committed seeds are only read.
  add_test(NAME fuzz.${target}
    COMMAND sh -c "mkdir -p '${work}' && exec '${SOLIDFARM_FUZZ_BIN}/${target}_fuzz' \
-max_total_time=${SOLIDFARM_FUZZ_SECONDS} -rss_limit_mb=1024 -max_len=65536 -print_final_stats=1 \
'${work}' '${PROJECT_SOURCE_DIR}/tests/fuzz/corpus/${target}'")
  set_tests_properties(fuzz.${target} PROPERTIES TIMEOUT 120)
endforeach()
