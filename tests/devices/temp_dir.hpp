#pragma once
// A scratch directory under /tmp, removed with everything in it when the test ends.

#include <filesystem>
#include <fstream>
#include <string>

#include <stdlib.h>

namespace moldcell::test {

struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const char* prefix = "moldcell") {
    std::string tmpl = std::string("/tmp/") + prefix + "-XXXXXX";
    path = mkdtemp(tmpl.data());
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::filesystem::path write(const std::string& name, const std::string& text) const {
    std::ofstream(path / name) << text;
    return path / name;
  }
};

}  // namespace moldcell::test
