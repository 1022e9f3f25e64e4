# The libFuzzer targets, a project of their own: libFuzzer needs clang, the main build is g++.
# The top-level build configures this with clang++ (tests/fuzz/fuzz.cmake); by hand:
#   cmake -S tests/fuzz -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ \
#         -DSOLIDFARM_MAIN_BUILD=build/release && cmake --build build/fuzz
#   build/fuzz/protocol_fuzz -max_total_time=600 build/fuzz/work-protocol tests/fuzz/corpus/protocol
cmake_minimum_required(VERSION 3.25)
project(solidfarm_fuzz LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "libFuzzer needs clang: configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

get_filename_component(SOLIDFARM_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
set(SOLIDFARM_ARCH "x86-64-v3" CACHE STRING "the -march of the main build")

find_package(embree 3.13 REQUIRED)
find_package(TBB REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(msgpack REQUIRED)
find_package(Freetype REQUIRED)  # libcore_render.a's contact sheet names

set(core "${SOLIDFARM_ROOT}/core")
# The code under test is instrumented for coverage and checked by AddressSanitizer and UBSan.
set(instrumented -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined)

# What the decoder needs but is not fuzzed (TileBuffer lives with the renderer) comes from the
# main build, compiled by g++: both compilers use libstdc++, and clang 14 rejects some of the
# renderer's constexpr AVX2 tables.
set(SOLIDFARM_MAIN_BUILD "" CACHE PATH "the main (g++) build folder, holding core/*/libcore_*.a")
if(NOT EXISTS "${SOLIDFARM_MAIN_BUILD}/core/render/libcore_render.a")
  message(FATAL_ERROR "set SOLIDFARM_MAIN_BUILD to a main build folder with core built")
endif()
add_library(fuzz_renderer INTERFACE)
target_link_libraries(fuzz_renderer INTERFACE
  "${SOLIDFARM_MAIN_BUILD}/core/render/libcore_render.a" "${SOLIDFARM_MAIN_BUILD}/core/texture/libcore_texture.a"
  "${SOLIDFARM_MAIN_BUILD}/core/quadrature/libcore_quadrature.a" embree TBB::tbb Freetype::Freetype)

add_library(fuzz_job STATIC ${core}/job/job.cpp)
target_include_directories(fuzz_job PUBLIC "${SOLIDFARM_ROOT}")
target_compile_options(fuzz_job PUBLIC "-march=${SOLIDFARM_ARCH}" PRIVATE ${instrumented})
target_link_libraries(fuzz_job PRIVATE tomlplusplus::tomlplusplus)

add_executable(protocol_fuzz protocol_fuzz.cpp ${core}/protocol/protocol.cpp)
target_compile_definitions(protocol_fuzz PRIVATE MSGPACK_NO_BOOST)
target_compile_options(protocol_fuzz PRIVATE ${instrumented})
target_link_options(protocol_fuzz PRIVATE -fsanitize=fuzzer,address,undefined)
target_include_directories(protocol_fuzz PRIVATE "${SOLIDFARM_ROOT}")
target_link_libraries(protocol_fuzz PRIVATE fuzz_job fuzz_renderer msgpackc-cxx)

add_executable(job_fuzz job_fuzz.cpp)
target_compile_options(job_fuzz PRIVATE ${instrumented})
target_link_options(job_fuzz PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(job_fuzz PRIVATE fuzz_job)

# The report's reading of report.json (master/report.cpp, instrumented); the rest of what the
# master links (farm, dispatcher, checkpoints, images) comes from the main build's g++ archives,
# as the renderer does above: the linker takes from them only what report.cpp calls.
find_package(nlohmann_json REQUIRED)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(OpenEXR REQUIRED)
find_package(PNG REQUIRED)
find_package(cppzmq REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(xxhash REQUIRED IMPORTED_TARGET libxxhash)  # the checkpoints' checksum
add_executable(report_fuzz report_fuzz.cpp ${SOLIDFARM_ROOT}/master/report.cpp)
target_compile_definitions(report_fuzz PRIVATE MSGPACK_NO_BOOST
  SOLIDFARM_CHARTS_SCRIPT="${SOLIDFARM_ROOT}/master/charts.py")
target_compile_options(report_fuzz PRIVATE "-march=${SOLIDFARM_ARCH}" ${instrumented})
target_link_options(report_fuzz PRIVATE -fsanitize=fuzzer,address,undefined)
target_include_directories(report_fuzz PRIVATE "${SOLIDFARM_ROOT}")
target_link_libraries(report_fuzz PRIVATE
  fuzz_job "${SOLIDFARM_MAIN_BUILD}/master/libsolidfarm_master_parts.a"
  "${SOLIDFARM_MAIN_BUILD}/core/protocol/libcore_protocol.a"
  "${SOLIDFARM_MAIN_BUILD}/core/curve/libcore_curve.a" fuzz_renderer
  nlohmann_json::nlohmann_json fmt::fmt spdlog::spdlog OpenEXR::OpenEXR PNG::PNG cppzmq msgpackc-cxx
  PkgConfig::xxhash)
