# devices: transports (libserialport, termios, TCP), discovery (libserialport + libusb), the
# Marlin host protocol, printer sessions and job streaming, the workcell (queue, SQLite journal).
# libserialport, libusb and SQLite stay inside src/ (STYLE.md); every source in src/ belongs to
# the library, so adding one touches no CMake file.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBSERIALPORT REQUIRED IMPORTED_TARGET libserialport)
pkg_check_modules(LIBUSB REQUIRED IMPORTED_TARGET libusb-1.0)
find_package(SQLite3 REQUIRED)

file(GLOB devices_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(moldcell_devices ${devices_sources})
add_library(moldcell::devices ALIAS moldcell_devices)
target_include_directories(moldcell_devices PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include PRIVATE src)
target_link_libraries(moldcell_devices
  PUBLIC moldcell::core Threads::Threads
  PRIVATE fmt::fmt PkgConfig::LIBSERIALPORT PkgConfig::LIBUSB SQLite::SQLite3)
