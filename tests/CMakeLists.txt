include(GoogleTest)

# One executable per test file, one CTest test per TEST.
function(solidfarm_test name)
  add_executable(${name} ${name}.cpp ${ARGN})
  target_link_libraries(${name} PRIVATE core GTest::gtest GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}")
  target_compile_definitions(${name} PRIVATE
    SOLIDFARM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    SOLIDFARM_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

solidfarm_test(noise_test)
solidfarm_test(texture_test)
solidfarm_test(kernel_test)
solidfarm_test(quadrature_test)
solidfarm_test(job_test)
solidfarm_test(scene_test)
solidfarm_test(render_test)
solidfarm_test(image_test)
solidfarm_test(protocol_test)
solidfarm_test(farm_test)
# the farm tests run the real executables
add_dependencies(farm_test solidfarm-master solidfarm-worker)
