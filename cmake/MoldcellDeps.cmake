# Every dependency comes from a Debian package (scripts/install-deps); nothing is downloaded.
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(tl-expected REQUIRED)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 QUIET)
find_package(ZLIB REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)

# CGAL is header-only; its compile flags are kept on the few targets that use it.
set(CGAL_DO_NOT_WARN_ABOUT_CMAKE_BUILD_TYPE TRUE)
find_package(CGAL REQUIRED)

# OpenVDB: Debian's FindOpenVDB.cmake insists on Boost.Iostreams, which only its delayed-
# loading file IO needs; we never read .vdb files, so the library is imported directly.
find_path(OPENVDB_INCLUDE_DIR openvdb/openvdb.h REQUIRED)
find_library(OPENVDB_LIBRARY openvdb REQUIRED)
find_package(Imath REQUIRED)
add_library(OpenVDB::openvdb INTERFACE IMPORTED)
target_include_directories(OpenVDB::openvdb INTERFACE ${OPENVDB_INCLUDE_DIR})
target_link_libraries(OpenVDB::openvdb INTERFACE ${OPENVDB_LIBRARY} Imath::Imath TBB::tbb)

# TetGen (libtet1.5-dev) has no CMake or pkg-config file.
find_path(TETGEN_INCLUDE_DIR tetgen.h REQUIRED)
find_library(TETGEN_LIBRARY tet REQUIRED)
add_library(TetGen::tetgen INTERFACE IMPORTED)
target_include_directories(TetGen::tetgen INTERFACE ${TETGEN_INCLUDE_DIR})
target_link_libraries(TetGen::tetgen INTERFACE ${TETGEN_LIBRARY})
target_compile_definitions(TetGen::tetgen INTERFACE TETLIBRARY)

pkg_check_modules(LIBSERIALPORT REQUIRED IMPORTED_TARGET libserialport)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
pkg_check_modules(POLYCLIPPING REQUIRED IMPORTED_TARGET polyclipping)
find_package(SQLite3 REQUIRED)

if(NOT TARGET CLI11::CLI11)
  find_path(CLI11_INCLUDE_DIR CLI/CLI.hpp REQUIRED)
  add_library(CLI11::CLI11 INTERFACE IMPORTED)
  target_include_directories(CLI11::CLI11 INTERFACE ${CLI11_INCLUDE_DIR})
endif()

if(MOLDCELL_TESTS)
  find_package(Catch2 2 REQUIRED)
  include(Catch)
endif()
