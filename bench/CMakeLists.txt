# Google Benchmark micro-benchmarks: bench/<area>_bench.cpp, one program each.
file(GLOB bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
foreach(src IN LISTS bench_srcs)
  get_filename_component(name ${src} NAME_WE)
  add_executable(mvam_${name} ${src})
  target_link_libraries(mvam_${name} PRIVATE memoryvam::memoryvam benchmark::benchmark)
  set_target_properties(mvam_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
  mvam_use_pch(mvam_${name})
endforeach()
