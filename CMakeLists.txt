cmake_minimum_required(VERSION 3.25)
project(solidfarm VERSION 0.1.0 DESCRIPTION "Filtered solid textures on a render farm" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# Every executable lands in build/bin/, whatever the preset (the README's commands rely on it).
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY "${PROJECT_SOURCE_DIR}/build/bin")

# One instruction set for every host that runs a build: tiles rendered on different hosts must agree
# bit for bit, so there is no run-time dispatch between vector paths that round differently.
set(SOLIDFARM_ARCH "x86-64-v3" CACHE STRING "the -march every translation unit is compiled for")

option(SOLIDFARM_BUILD_TESTS "build the GoogleTest suite" ON)
option(SOLIDFARM_BUILD_BENCH "build the Google Benchmark programs" ON)
option(SOLIDFARM_FUZZ "build the libFuzzer targets (needs clang) and run them as tests" ON)

find_package(embree 3.13 REQUIRED)
find_package(OpenEXR REQUIRED)
find_package(TBB REQUIRED)
find_package(cppzmq REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(msgpack REQUIRED)  # Debian names msgpack-cxx 4 "msgpack", target msgpackc-cxx
find_package(PNG REQUIRED)
find_package(Freetype REQUIRED)  # the contact sheet's names (core/render/image.cpp)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(Threads REQUIRED)
find_package(SQLite3 REQUIRED)  # the service's queue (master/service/queue.h)
find_package(PkgConfig REQUIRED)
# xxHash's XXH3: the tile files' checksum (master/checkpoint.h), a 16 KB tile in about a
# microsecond where FNV-1a took 30.
pkg_check_modules(xxhash REQUIRED IMPORTED_TARGET libxxhash)

add_subdirectory(core)
add_subdirectory(master)
add_subdirectory(worker)

if(SOLIDFARM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
  if(SOLIDFARM_FUZZ)
    include(tests/fuzz/fuzz.cmake)
  endif()
endif()

if(SOLIDFARM_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()
