cmake_minimum_required(VERSION 3.25)
project(moldcell VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MOLDCELL_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(MOLDCELL_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
option(MOLDCELL_TESTS "Build the tests" ON)
option(MOLDCELL_BENCH "Build the benchmarks" ON)

add_compile_options(-Wall -Wextra)
if(MOLDCELL_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(MOLDCELL_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(MoldcellDeps)
include(MoldcellModules)

set(MOLDCELL_SHARED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared" CACHE PATH "The shared/ folder (test models)")
set(MOLDCELL_MODELS_DIR "${MOLDCELL_SHARED_DIR}/models")

# One library per module folder (DESIGN.md); each is added once it has code. A narrower list
# builds less: the sanitizer stage of `make test` builds core alone. The subcommands and tests
# of modules left out are left out too.
set(MOLDCELL_MODULES "core;planner;fabrication;devices;sim" CACHE STRING "Modules to build (core is always built)")
foreach(module core planner fabrication devices sim)
  if((module STREQUAL "core" OR module IN_LIST MOLDCELL_MODULES) AND
     EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
add_subdirectory(app)

if(MOLDCELL_FUZZ)
  add_subdirectory(fuzz)
endif()
if(MOLDCELL_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MOLDCELL_BENCH)
  add_subdirectory(bench)
endif()
