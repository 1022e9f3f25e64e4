# The farm's wire messages: one schema, one encoder, one checking decoder.
add_library(core_protocol protocol.cpp)
target_link_libraries(core_protocol PUBLIC core_headers core_render msgpackc-cxx)
# msgpack-cxx without Boost: solidfarm needs only its core types.
target_compile_definitions(core_protocol PUBLIC MSGPACK_NO_BOOST)
