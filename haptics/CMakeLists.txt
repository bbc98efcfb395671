# The real-time layer (1 kHz loop, devices, force safety, state exchange).
file(GLOB ENDO_HAPTICS_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(ENDO_HAPTICS_SOURCES)
  add_library(endo_haptics STATIC ${ENDO_HAPTICS_SOURCES})
  target_link_libraries(endo_haptics PUBLIC endo_engine Threads::Threads PRIVATE endo_warnings)
endif()

# endo_udp_bridge: plays a scripted-device file to a UdpDevice at 1 kHz
# (docs/udp-device-protocol.md) and prints the forces it receives.
if(TARGET endo_haptics)
  add_executable(endo_udp_bridge examples/udp_script_bridge.cpp)
  target_link_libraries(endo_udp_bridge PRIVATE endo_haptics endo_warnings)
  set_target_properties(endo_udp_bridge PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
endif()
