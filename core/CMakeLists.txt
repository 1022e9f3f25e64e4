# core: the shared renderer, a library that master, worker, tests and benchmarks link.
add_library(core
  # math, noise, textures (paper section 1.1, section 5)
  noise.cpp
  texture.cpp
  figure1.cpp
  # kernels and quadrature (sections 2 and 3)
  kernel.cpp
  weight.cpp
  quadrature.cpp
  # job file, scene, camera, renderer, images
  job.cpp
  scene.cpp
  camera.cpp
  render.cpp
  image.cpp
  # the farm's wire messages
  protocol.cpp
)
add_library(solidfarm::core ALIAS core)

target_include_directories(core PUBLIC "${PROJECT_SOURCE_DIR}")
target_compile_options(core PUBLIC "-march=${SOLIDFARM_ARCH}")
target_link_libraries(core
  PUBLIC
    embree
    OpenEXR::OpenEXR
    TBB::tbb
    cppzmq
    spdlog::spdlog
    fmt::fmt
    msgpackc-cxx
    Threads::Threads
  PRIVATE
    tomlplusplus::tomlplusplus
    PNG::PNG
)
# msgpack-cxx without Boost: solidfarm needs only its core types.
target_compile_definitions(core PUBLIC MSGPACK_NO_BOOST)
