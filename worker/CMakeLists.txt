add_executable(solidfarm-worker main.cpp worker.cpp render_loop.cpp)
# solidfarm_curve: the key files and socket options the master uses too.
target_link_libraries(solidfarm-worker PRIVATE core solidfarm_curve CLI11::CLI11)
