# Paper sections 1.1 and 5: noise, turbulence, the textures, clamping, figure 1. Pure.
add_library(core_texture noise.cpp texture.cpp figure1.cpp)
target_link_libraries(core_texture PUBLIC core_headers)
