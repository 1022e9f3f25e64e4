# core: the shared renderer. Its rooms are separate libraries, each in a folder of its own, so that
# each may use only what docs/architecture.md allows: the textures and the quadrature are pure (the
# standard library only), the job file needs toml++, the renderer Embree, TBB and OpenEXR, the
# protocol msgpack-cxx, the CURVE keys libzmq. `core` gathers them for master, worker, tests and
# benchmarks.

# The small value types every room shares (vec.h, color.h, footprint.h, ...), and the include root:
# every room sees the project root, so includes read "core/texture/noise.h".
add_library(core_headers INTERFACE)
target_include_directories(core_headers INTERFACE "${PROJECT_SOURCE_DIR}")
target_compile_options(core_headers INTERFACE "-march=${SOLIDFARM_ARCH}")

add_subdirectory(texture)     # core_texture: paper sections 1.1 and 5
add_subdirectory(quadrature)  # core_quadrature: paper sections 2 and 3
add_subdirectory(job)         # core_job: the job file
add_subdirectory(render)      # core_render: scene, camera, tiles, images
add_subdirectory(protocol)    # core_protocol: the farm's wire messages
add_subdirectory(curve)       # core_curve: CURVE keys and the ZAP allow-list (master and worker)

add_library(core INTERFACE)
add_library(solidfarm::core ALIAS core)
target_link_libraries(core INTERFACE
  core_texture core_quadrature core_job core_render core_protocol
  cppzmq spdlog::spdlog fmt::fmt Threads::Threads)
