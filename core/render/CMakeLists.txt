# Scene, camera, the tile renderer, images.
add_library(core_render scene.cpp hit_lanes.cpp camera.cpp render.cpp image.cpp tile_check.cpp)
target_link_libraries(core_render
  PUBLIC core_texture core_quadrature core_job embree TBB::tbb
  PRIVATE OpenEXR::OpenEXR PNG::PNG Freetype::Freetype)
# The contact sheet's names are set in DejaVu Sans (Debian's fonts-dejavu-core), found here once.
find_file(SOLIDFARM_LABEL_FONT DejaVuSans.ttf
  PATHS /usr/share/fonts/truetype/dejavu /usr/share/fonts/dejavu NO_DEFAULT_PATH REQUIRED)
target_compile_definitions(core_render PRIVATE SOLIDFARM_LABEL_FONT="${SOLIDFARM_LABEL_FONT}")
