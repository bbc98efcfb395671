# The simulation library: deterministic, no threads, no devices, no clock.
# Each module directory is globbed, so adding a source file needs no edit here.
file(GLOB ENDO_ENGINE_SOURCES CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/anatomy/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/guidewire/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/contact/*.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/tracking/*.cpp)
add_library(endo_engine STATIC ${ENDO_ENGINE_SOURCES})
target_include_directories(endo_engine PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endo_engine
  PUBLIC Eigen3::Eigen yaml-cpp
  PRIVATE endo_warnings endo_cholmod ZLIB::ZLIB assimp::assimp fcl)
target_link_libraries(endo_engine PUBLIC endo_cholmod)
