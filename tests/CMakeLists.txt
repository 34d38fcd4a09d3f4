# One CTest test per GoogleTest suite (cmake/MvamSuiteTests.cmake.in says why): the program lists its suites after it
# is linked, and a script CTest runs turns the list into tests labelled by kind and area (`ctest -L parity`,
# `ctest -L memory`, `ctest -R train.TrainStages`).
function(mvam_add_suites exe area kind)
  cmake_parse_arguments(A "" "TIMEOUT" "" ${ARGN})
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 1500)
  endif()
  set(MVAM_SUITES_EXE ${exe})
  set(MVAM_SUITES_AREA ${area})
  set(MVAM_SUITES_KIND ${kind})
  set(MVAM_SUITES_TIMEOUT ${A_TIMEOUT})
  set(MVAM_SUITES_LIST ${CMAKE_CURRENT_BINARY_DIR}/${exe}_suites.txt)
  set(MVAM_SUITES_EXE_PATH ${CMAKE_CURRENT_BINARY_DIR}/${exe})
  add_custom_command(TARGET ${exe} POST_BUILD
      COMMAND ${exe} --gtest_list_tests > ${MVAM_SUITES_LIST}
      WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} VERBATIM)
  configure_file(${PROJECT_SOURCE_DIR}/cmake/MvamSuiteTests.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/${exe}_suites.cmake @ONLY)
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES ${CMAKE_CURRENT_BINARY_DIR}/${exe}_suites.cmake)
endfunction()

# One test program per area (tests/<area>/*_test.cpp), linked against that area only.
# Labels come from the suite name: *Parity* -> parity, *Slow* -> slow; the sim area adds sim; the rest is unit.
foreach(area IN LISTS MVAM_AREAS)
  file(GLOB test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/*_test.cpp)
  if(NOT test_srcs)
    continue()
  endif()
  set(exe mvam_test_${area})
  add_executable(${exe} ${test_srcs})
  target_include_directories(${exe} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${exe} PRIVATE mvam_${area} GTest::gtest GTest::gtest_main)
  target_compile_definitions(${exe} PRIVATE
      MVAM_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
      MVAM_PYTHON="/usr/bin/python3")
  get_property(no_pch GLOBAL PROPERTY MVAM_NO_PCH_${area})
  if(NOT no_pch)
    mvam_use_pch(${exe})
  endif()
  set(kind unit)
  if(area STREQUAL "sim" OR area STREQUAL "collect")
    set(kind sim)
  endif()
  mvam_add_suites(${exe} ${area} ${kind})
endforeach()

# The command line itself (tests/cli/): runs the built `memoryvam` binary (its datasets come from `collect`).
if(TARGET memoryvam_cli AND MVAM_WITH_SIM)
  add_executable(mvam_test_cli ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.cpp)
  target_link_libraries(mvam_test_cli PRIVATE GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
  target_compile_definitions(mvam_test_cli PRIVATE MVAM_CLI="$<TARGET_FILE:memoryvam_cli>" MVAM_PYTHON="/usr/bin/python3"
                                                   MVAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(mvam_test_cli memoryvam_cli)
  mvam_add_suites(mvam_test_cli cli unit)
endif()

# The policy server end to end (tests/serve_e2e/): the built `memoryvam serve` driven by scripts/policy_client.py,
# and membench episodes through an in-process server against eval::run_rollouts (links eval and serve together).
if(TARGET memoryvam_cli AND TARGET mvam_serve AND TARGET mvam_eval)
  file(GLOB serve_e2e_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/serve_e2e/*_test.cpp)
  add_executable(mvam_test_serve_e2e ${serve_e2e_srcs})
  target_include_directories(mvam_test_serve_e2e PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(mvam_test_serve_e2e PRIVATE mvam_eval mvam_serve GTest::gtest GTest::gtest_main)
  target_compile_definitions(mvam_test_serve_e2e PRIVATE MVAM_CLI="$<TARGET_FILE:memoryvam_cli>"
                                                          MVAM_PYTHON="/usr/bin/python3")
  mvam_use_pch(mvam_test_serve_e2e)
  add_dependencies(mvam_test_serve_e2e memoryvam_cli)
  mvam_add_suites(mvam_test_serve_e2e serve unit TIMEOUT 300)
endif()

# The serve wire codec without libtorch (tests/serve_wire/): built with no precompiled header and linked against the
# client library alone, so this program is also the check that a robot process can use them without libtorch.
if(TARGET mvam_serve_client)
  add_executable(mvam_test_serve_wire ${CMAKE_CURRENT_SOURCE_DIR}/serve_wire/wire_test.cpp)
  target_include_directories(mvam_test_serve_wire PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(mvam_test_serve_wire PRIVATE mvam_serve_client GTest::gtest GTest::gtest_main)
  target_compile_definitions(mvam_test_serve_wire PRIVATE MVAM_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
                                                          MVAM_PYTHON="/usr/bin/python3"
                                                          MVAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  mvam_add_suites(mvam_test_serve_wire serve unit)
endif()
