# The worker's render thread as a library: the executable and its unit test run the same code.
add_library(solidfarm_worker_parts STATIC render_loop.cpp)
target_link_libraries(solidfarm_worker_parts PUBLIC core)

add_executable(solidfarm-worker main.cpp worker.cpp)
target_link_libraries(solidfarm-worker PRIVATE solidfarm_worker_parts core core_curve CLI11::CLI11)
