# Google Benchmark programs (MVPOSE_BUILD_BENCHMARKS). Run single-threaded
# and pinned to one core for comparable numbers, e.g.
#   taskset -c 0 build/tests/bench/mvpose_bench_superquadric
# See docs/performance.md for the measured numbers and their targets.
mvpose_add_executable(NAME mvpose_bench_superquadric
  SOURCES superquadric_bench.cc
  LINK_LIBS mvpose::superquadric benchmark::benchmark benchmark::benchmark_main)
if(TARGET mvpose_tracking AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tracking_bench.cc)
  mvpose_add_executable(NAME mvpose_bench_tracking
    SOURCES tracking_bench.cc
    LINK_LIBS mvpose::tracking benchmark::benchmark benchmark::benchmark_main)
endif()
if(TARGET mvpose_exemplar AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/chamfer_bench.cc)
  mvpose_add_executable(NAME mvpose_bench_chamfer
    SOURCES chamfer_bench.cc
    LINK_LIBS mvpose::exemplar benchmark::benchmark benchmark::benchmark_main)
endif()
