# Paper sections 2 and 3: footprint kernels, weights, quadrature (and the composite rule of the
# octave mode, past the paper). Pure.
add_library(core_quadrature kernel.cpp weight.cpp quadrature.cpp cubature.cpp composite.cpp)
target_link_libraries(core_quadrature PUBLIC core_headers)
