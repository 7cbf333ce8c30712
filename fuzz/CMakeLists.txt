# libFuzzer target for the mesh readers (configure with CC=clang CXX=clang++ -DMOLDCELL_FUZZ=ON).
# It compiles only the reader sources, so no CGAL translation unit is built with clang.
add_executable(fuzz_mesh_readers
  fuzz_mesh_readers.cpp
  ${PROJECT_SOURCE_DIR}/core/src/mesh_io.cpp
  ${PROJECT_SOURCE_DIR}/core/src/mesh.cpp
  ${PROJECT_SOURCE_DIR}/core/src/error.cpp
  ${PROJECT_SOURCE_DIR}/core/src/atomic_file.cpp
)
target_include_directories(fuzz_mesh_readers PRIVATE ${PROJECT_SOURCE_DIR}/core/include)
target_link_libraries(fuzz_mesh_readers PRIVATE tl::expected fmt::fmt ZLIB::ZLIB)
target_link_options(fuzz_mesh_readers PRIVATE -fsanitize=fuzzer)
