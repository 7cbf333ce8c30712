#pragma once
// One reader for every JSON config (Klipper's configfile.py is the model): defaults come from
// the parameter struct's member initialisers, every field is bounds-checked, and unknown keys
// are rejected with all of them named in one message.
//
// A parameter struct describes itself once, in a free function found by ADL:
//
//   void describe(PrinterProfile& p, FieldVisitor& v) {
//     v.field("bed_x_mm", p.bed_x_mm, {.min = 10, .max = 2000});
//     v.field("start_gcode", p.start_gcode);
//   }
//
// and the same description reads (read_config), writes (to_json) and documents it.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <moldcell/core/error.hpp>

namespace moldcell::core {

struct Bounds {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
};

class FieldVisitor {
 public:
  virtual ~FieldVisitor() = default;
  virtual void field(const char* key, double& value, Bounds bounds = {}) = 0;
  virtual void field(const char* key, int& value, Bounds bounds = {}) = 0;
  virtual void field(const char* key, bool& value) = 0;
  virtual void field(const char* key, std::string& value) = 0;
  /// A string restricted to a set of choices.
  virtual void choice(const char* key, std::string& value, const std::vector<std::string>& choices) = 0;
  virtual void field(const char* key, std::vector<double>& value, Bounds bounds = {}) = 0;
  /// A nested object described by `body`.
  virtual void object(const char* key, const std::function<void(FieldVisitor&)>& body) = 0;
  /// A condition on values already visited that one field's bounds cannot state (a minimum
  /// below its maximum, an angle the direction grid can reach). A reader reports `key` with
  /// `expected` ("must be ...") when `ok` is false, so that a value that passes reading never
  /// fails later; writers ignore it.
  virtual void check(bool ok, const char* key, const std::string& expected) {
    (void)ok;
    (void)key;
    (void)expected;
  }
};

/// Applies `j` over `describe_fn`'s defaults. `context` names the file or section in messages.
/// Errors: Config, listing every unknown key and every bad value.
Result<void> apply_json(const nlohmann::json& j, const std::function<void(FieldVisitor&)>& describe_fn,
                        const std::string& context);
/// The JSON of the values as `describe_fn` sees them (the resolved config).
nlohmann::json fields_to_json(const std::function<void(FieldVisitor&)>& describe_fn);

/// Parses a JSON file (comments allowed). The path is checked first: a folder, FIFO or device
/// is refused without opening it. Errors: FileNotFound, InvalidArgument (not a regular file),
/// Config (syntax with line and column, or a key repeated in one object).
Result<nlohmann::json> read_json_file(const std::filesystem::path& path);
/// Writes JSON pretty-printed. Errors: Io.
Result<void> write_json_file(const nlohmann::json& j, const std::filesystem::path& path);

/// read_config<T>(json, context): T's defaults overlaid with `j`.
template <class T>
Result<T> read_config(const nlohmann::json& j, const std::string& context) {
  T value{};
  auto r = apply_json(
      j, [&](FieldVisitor& v) { describe(value, v); }, context);
  if (!r) return tl::unexpected(r.error());
  return value;
}

/// load_config<T>(path): reads the file and applies it over T's defaults.
template <class T>
Result<T> load_config(const std::filesystem::path& path) {
  auto j = read_json_file(path);
  if (!j) return tl::unexpected(j.error());
  return read_config<T>(*j, path.string());
}

template <class T>
nlohmann::json to_json(T value) {
  return fields_to_json([&](FieldVisitor& v) { describe(value, v); });
}

}  // namespace moldcell::core
