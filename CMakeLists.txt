cmake_minimum_required(VERSION 3.25)

project(mvpose
  VERSION 0.1.0
  DESCRIPTION "Multi-view 3D human pose recovery with adaptive body models"
  LANGUAGES CXX)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(GNUInstallDirs)
include(MvposeHelpers)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

# Developer options default to ON only when mvpose is the top-level project;
# a consumer that adds mvpose as a subdirectory gets a quiet library.
option(MVPOSE_BUILD_TESTS "Build the GoogleTest suites" ${PROJECT_IS_TOP_LEVEL})
option(MVPOSE_BUILD_BENCHMARKS "Build the Google Benchmark programs" ${PROJECT_IS_TOP_LEVEL})
option(MVPOSE_BUILD_CLI "Build the mvpose command-line program" ON)
option(MVPOSE_WARNINGS "Compile mvpose's own code with extra warnings" ${PROJECT_IS_TOP_LEVEL})
option(MVPOSE_WARNINGS_AS_ERRORS "Treat warnings in mvpose's own code as errors" OFF)
option(MVPOSE_CLANG_TIDY "Run clang-tidy while compiling" OFF)
set(MVPOSE_SANITIZE "" CACHE STRING "Sanitizers for mvpose's own targets, e.g. address,undefined")

# The static libraries must form a DAG that follows docs/architecture.md.
set_property(GLOBAL PROPERTY GLOBAL_DEPENDS_NO_CYCLES ON)

if(MVPOSE_CLANG_TIDY)
  find_program(MVPOSE_CLANG_TIDY_EXE NAMES clang-tidy clang-tidy-14 REQUIRED)
  set(CMAKE_CXX_CLANG_TIDY "${MVPOSE_CLANG_TIDY_EXE}")
endif()

# Dependencies (all from Debian packages, see .ci/setup).
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(TBB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs video videoio)
find_package(Ceres 2 REQUIRED)
find_package(NLopt 2 REQUIRED CONFIG)
if(TARGET NLopt::nlopt)
  set(MVPOSE_NLOPT_TARGET NLopt::nlopt)
else()
  set(MVPOSE_NLOPT_TARGET NLopt::nlopt_cxx)
endif()

add_subdirectory(libsuperquadric)
add_subdirectory(libexemplar)
add_subdirectory(libadapt)
add_subdirectory(libtracking)
add_subdirectory(libmvpose)
if(MVPOSE_BUILD_CLI)
  add_subdirectory(cli)
endif()

if(MVPOSE_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(MVPOSE_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(tests/bench)
endif()

mvpose_install_package()
