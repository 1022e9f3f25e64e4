# Scene, camera, the tile renderer, images.
add_library(core_render scene.cpp hit_lanes.cpp camera.cpp render.cpp image.cpp tile_check.cpp)
target_link_libraries(core_render
  PUBLIC core_texture core_quadrature core_job embree TBB::tbb
  PRIVATE OpenEXR::OpenEXR PNG::PNG)
