# A downstream project that extends the recogniser of an installed mvpose
# with its own rendering-verification cue (docs/extending.md):
#   cmake -S examples/custom_cue -B build-custom-cue -DCMAKE_PREFIX_PATH=<install prefix>
#   cmake --build build-custom-cue && build-custom-cue/mvpose_custom_cue
cmake_minimum_required(VERSION 3.25)
project(mvpose_custom_cue LANGUAGES CXX)

find_package(mvpose 0.1 CONFIG REQUIRED)

add_executable(mvpose_custom_cue main.cc)
# mvpose::mvpose brings the lower layers (superquadric, exemplar, adapt,
# tracking), OpenCV core and C++20 with it.
target_link_libraries(mvpose_custom_cue PRIVATE mvpose::mvpose)
