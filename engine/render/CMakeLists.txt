# The EGL headless renderer: its own library so the simulation library stays
# free of GL. Reads snapshots, never the live state. PNG and JPEG frames.
file(GLOB ENDO_RENDER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(ENDO_RENDER_SOURCES)
  add_library(endo_render STATIC ${ENDO_RENDER_SOURCES})
  target_link_libraries(endo_render PUBLIC endo_engine OpenGL::OpenGL OpenGL::EGL PNG::PNG JPEG::JPEG PRIVATE endo_warnings)
endif()
