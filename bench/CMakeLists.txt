# Google Benchmark programs: built with everything else, run by hand (see docs/ and the notes).
function(solidfarm_bench name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE core benchmark::benchmark benchmark::benchmark_main)
endfunction()

solidfarm_bench(noise_bench)
solidfarm_bench(quadrature_bench)
solidfarm_bench(render_bench)
