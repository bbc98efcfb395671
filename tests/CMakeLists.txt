# One test executable per tests/<module>/test_*.cpp file, discovered by ctest.
find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB ENDO_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*/test_*.cpp)
foreach(src ${ENDO_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  get_filename_component(dir ${src} DIRECTORY)
  get_filename_component(module ${dir} NAME)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE endo_engine GTest::gtest GTest::gtest_main endo_warnings)
  foreach(lib endo_render endo_haptics endo_trainer)
    if(TARGET ${lib})
      target_link_libraries(${name} PRIVATE ${lib})
    endif()
  endforeach()
  target_compile_definitions(${name} PRIVATE
    ENDO_SHARED_DIR="${ENDO_SHARED_DIR}"
    ENDO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  gtest_discover_tests(${name}
    TEST_PREFIX "${module}."
    WORKING_DIRECTORY ${PROJECT_BINARY_DIR}/tests
    DISCOVERY_TIMEOUT 60
    PROPERTIES TIMEOUT 600)
endforeach()

if(ENDO_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB ENDO_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/bench_*.cpp)
  foreach(src ${ENDO_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE endo_engine benchmark::benchmark endo_warnings)
    foreach(lib endo_render endo_haptics endo_trainer)
      if(TARGET ${lib})
        target_link_libraries(${name} PRIVATE ${lib})
      endif()
    endforeach()
    target_compile_definitions(${name} PRIVATE ENDO_SHARED_DIR="${ENDO_SHARED_DIR}" ENDO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
  endforeach()
endif()
