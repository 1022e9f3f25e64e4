# CURVE keys and the ZAP allow-list: the master serves with them, the worker connects with them.
add_library(core_curve curve.cpp)
target_link_libraries(core_curve PUBLIC core_headers cppzmq spdlog::spdlog)
