add_executable(solidfarm-master
  main.cpp farm.cpp dispatcher.cpp local_workers.cpp progress.cpp images.cpp report.cpp json.cpp)
target_link_libraries(solidfarm-master PRIVATE core CLI11::CLI11)
