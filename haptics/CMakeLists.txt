# The real-time layer (1 kHz loop, devices, force safety, state exchange).
file(GLOB ENDO_HAPTICS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(ENDO_HAPTICS_SOURCES)
  add_library(endo_haptics STATIC ${ENDO_HAPTICS_SOURCES})
  target_link_libraries(endo_haptics PUBLIC endo_engine Threads::Threads PRIVATE endo_warnings)
endif()
