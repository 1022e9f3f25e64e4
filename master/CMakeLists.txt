add_executable(solidfarm-master main.cpp)
target_link_libraries(solidfarm-master PRIVATE core CLI11::CLI11)
