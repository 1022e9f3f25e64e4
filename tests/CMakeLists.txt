include(GoogleTest)

# One executable per test file, one CTest test per TEST.
# solidfarm_test(NAME LIBRARY...): NAME.cpp linked with the core rooms it tests.
function(solidfarm_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}")
  target_compile_definitions(${name} PRIVATE
    SOLIDFARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    SOLIDFARM_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

solidfarm_test(noise_test core_texture)
solidfarm_test(texture_test core_texture)
solidfarm_test(kernel_test core_quadrature)
solidfarm_test(quadrature_test core_quadrature core_texture)
# issue 14: the composite rule of the octave mode and the flat pixel kernel
solidfarm_test(composite_test core_quadrature)
solidfarm_test(job_test core_job)
solidfarm_test(scene_test core_render)
solidfarm_test(render_test core_render)
solidfarm_test(tile_check_test core_render)
solidfarm_test(edges_test core_render)
# issue 16: the resolving adaptive rule against a converged reference
solidfarm_test(resolution_test core_render)
# issue 16: the paper's v_o against the footprint ellipse's semi-minor axis
solidfarm_test(ellipse_test core_quadrature)
solidfarm_test(image_test core_render OpenEXR::OpenEXR PNG::PNG)
solidfarm_test(protocol_test core_protocol)
solidfarm_test(farm_test core nlohmann_json::nlohmann_json)
solidfarm_test(cli_test core)
# these tests run the real executables
add_dependencies(farm_test solidfarm-master solidfarm-worker)
add_dependencies(cli_test solidfarm-master solidfarm-worker)
solidfarm_test(stability_test core_render fmt::fmt)
solidfarm_test(report_test solidfarm_master_parts nlohmann_json::nlohmann_json fmt::fmt)
add_dependencies(report_test solidfarm-master solidfarm-worker)
# issue 7: the farm under failure and attack, real processes and sockets
solidfarm_test(failure_test solidfarm_master_parts nlohmann_json::nlohmann_json)
add_dependencies(failure_test solidfarm-master solidfarm-worker)
solidfarm_test(security_test core core_curve nlohmann_json::nlohmann_json)
solidfarm_test(farm_hardening_test solidfarm_master_parts nlohmann_json::nlohmann_json)
# issue 15: leases sized tile by tile (the dispatcher alone, no sockets)
solidfarm_test(dispatcher_test solidfarm_master_parts)
# issue 15: the worker's render thread hands a lease's results over at its end
solidfarm_test(render_loop_test solidfarm_worker_parts)
# issue 15: the tile log a record a tile, taken apart byte by byte
solidfarm_test(checkpoint_test solidfarm_master_parts nlohmann_json::nlohmann_json)
add_dependencies(farm_hardening_test solidfarm-master solidfarm-worker)
add_dependencies(security_test solidfarm-master solidfarm-worker)
# issue 12: files, jobs and reports under hostile input (docs/security.md, "Hardening")
solidfarm_test(hardening_test core nlohmann_json::nlohmann_json fmt::fmt)
add_dependencies(hardening_test solidfarm-master solidfarm-worker)
# issue 14 section 2: the octave mode
solidfarm_test(octave_test core_render)
# issue 13: the farm as a service (serve, submit, status, cancel, wait)
solidfarm_test(service_test solidfarm_master_parts nlohmann_json::nlohmann_json)
add_dependencies(service_test solidfarm-master solidfarm-worker)
solidfarm_test(queue_test solidfarm_master_parts SQLite::SQLite3)
