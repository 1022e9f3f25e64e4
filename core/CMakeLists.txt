# core: the shared renderer. Its rooms are separate libraries so that each may use only what
# docs/architecture.md allows: the textures and the quadrature are pure (the standard library only),
# the job file needs toml++, the renderer Embree, TBB and OpenEXR, the protocol msgpack-cxx.
# `core` gathers them for master, worker, tests and benchmarks.

# Every room sees the project root, so includes read "core/noise.h".
add_library(core_headers INTERFACE)
target_include_directories(core_headers INTERFACE "${PROJECT_SOURCE_DIR}")
target_compile_options(core_headers INTERFACE "-march=${SOLIDFARM_ARCH}")

# Paper sections 1.1 and 5: noise, turbulence, the textures, clamping, figure 1.
add_library(core_texture noise.cpp texture.cpp figure1.cpp)
target_link_libraries(core_texture PUBLIC core_headers)

# Paper sections 2 and 3: footprint kernels, weights, quadrature.
add_library(core_quadrature kernel.cpp weight.cpp quadrature.cpp)
target_link_libraries(core_quadrature PUBLIC core_headers)

# The job file.
add_library(core_job job.cpp)
target_link_libraries(core_job PUBLIC core_headers PRIVATE tomlplusplus::tomlplusplus)

# Scene, camera, the tile renderer, images.
add_library(core_render scene.cpp camera.cpp render.cpp image.cpp)
target_link_libraries(core_render
  PUBLIC core_texture core_quadrature core_job embree TBB::tbb
  PRIVATE OpenEXR::OpenEXR PNG::PNG)

# The farm's wire messages.
add_library(core_protocol protocol.cpp)
target_link_libraries(core_protocol PUBLIC core_headers core_render msgpackc-cxx)
# msgpack-cxx without Boost: solidfarm needs only its core types.
target_compile_definitions(core_protocol PUBLIC MSGPACK_NO_BOOST)

add_library(core INTERFACE)
add_library(solidfarm::core ALIAS core)
target_link_libraries(core INTERFACE
  core_texture core_quadrature core_job core_render core_protocol
  cppzmq spdlog::spdlog fmt::fmt Threads::Threads)
