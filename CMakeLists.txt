cmake_minimum_required(VERSION 3.25)
project(endotrainer VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(ENDO_WARNINGS_AS_ERRORS "Treat warnings in endotrainer code as errors" ON)
option(ENDO_BUILD_TESTS "Build the test suite" ON)
option(ENDO_BUILD_BENCH "Build the benchmarks in tests/bench" ON)

# Every dependency comes from Debian's packages (scripts/packages.txt).
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(ZLIB REQUIRED)
find_package(assimp REQUIRED)
find_package(fcl REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(Threads REQUIRED)
find_package(SQLite3 REQUIRED)
# Headless rendering: EGL through GLVND (surfaceless Mesa / llvmpipe), PNG frames.
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)
find_package(PNG REQUIRED)
# Live view (trainer/live_view.h): JPEG frames (libjpeg-turbo's libjpeg API) and
# HTTP (libmicrohttpd, which ships a pkg-config file and no CMake config).
find_package(JPEG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MICROHTTPD REQUIRED IMPORTED_TARGET libmicrohttpd)

# SuiteSparse 5.12 ships no CMake config (REFERENCES.md): find CHOLMOD by hand.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
add_library(endo_cholmod INTERFACE)
target_include_directories(endo_cholmod SYSTEM INTERFACE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(endo_cholmod INTERFACE ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY})

# Warnings for our own targets; third-party headers come in as SYSTEM includes.
add_library(endo_warnings INTERFACE)
target_compile_options(endo_warnings INTERFACE -Wall -Wextra -Wpedantic)
if(ENDO_WARNINGS_AS_ERRORS)
  target_compile_options(endo_warnings INTERFACE -Werror)
endif()

# Where the shared material (../shared beside the checkout) lives; tests that
# need it skip with a message where it is absent.
set(ENDO_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "The team's shared folder")

add_subdirectory(engine)
add_subdirectory(engine/render)
add_subdirectory(haptics)
add_subdirectory(trainer)

if(ENDO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
