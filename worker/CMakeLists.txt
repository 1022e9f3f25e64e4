add_executable(solidfarm-worker main.cpp worker.cpp render_loop.cpp)
target_link_libraries(solidfarm-worker PRIVATE core core_curve CLI11::CLI11)
