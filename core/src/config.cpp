#include <moldcell/core/config.hpp>

#include <moldcell/core/atomic_file.hpp>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace moldcell::core {
namespace {

// "a number in [0, 180]", "a whole number of at least 1": what a bounded field expects.
std::string expected_range(const char* what, Bounds b) {
  const bool lo = std::isfinite(b.min), hi = std::isfinite(b.max);
  if (lo && hi) return fmt::format("{} in [{}, {}]", what, b.min, b.max);
  if (lo) return fmt::format("{} of at least {}", what, b.min);
  if (hi) return fmt::format("{} of at most {}", what, b.max);
  return what;
}

// "a string", "an array": the JSON type of a value, for "must be ..., not ..." messages.
std::string type_of(const nlohmann::json& v) {
  if (v.is_number()) return "a number";
  if (v.is_boolean()) return "true/false";
  if (v.is_null()) return "null";
  const std::string name = v.type_name();
  return (name[0] == 'a' || name[0] == 'o' ? "an " : "a ") + name;
}

// Reads values from a JSON object into the described fields, collecting every problem.
class JsonReader final : public FieldVisitor {
 public:
  JsonReader(const nlohmann::json& j, std::string path, std::vector<std::string>& problems)
      : j_(j), path_(std::move(path)), problems_(problems) {}

  void field(const char* key, double& value, Bounds bounds) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_number())
      return bad(key, fmt::format("must be {}, not {}", expected_range("a number", bounds), type_of(*v)));
    const double d = v->get<double>();
    if (!std::isfinite(d) || d < bounds.min || d > bounds.max)
      return bad(key, fmt::format("= {} is out of range: expected {}", v->dump(),
                                  expected_range("a number", bounds)));
    value = d;
  }
  void field(const char* key, int& value, Bounds bounds) override {
    const auto* v = take(key);
    if (!v) return;
    // An int field takes any JSON number with a whole value (5 and 5.0), inside its bounds and int's.
    const Bounds b{std::max(bounds.min, double(std::numeric_limits<int>::min())),
                   std::min(bounds.max, double(std::numeric_limits<int>::max()))};
    if (!v->is_number())
      return bad(key, fmt::format("must be {}, not {}", expected_range("a whole number", b), type_of(*v)));
    const double d = v->get<double>();
    if (!std::isfinite(d) || d < b.min || d > b.max)
      return bad(key, fmt::format("= {} is out of range: expected {}", v->dump(),
                                  expected_range("a whole number", b)));
    if (d != std::floor(d)) return bad(key, fmt::format("= {} must be a whole number", v->dump()));
    value = static_cast<int>(d);
  }
  void field(const char* key, bool& value) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_boolean()) return bad(key, fmt::format("must be true or false, not {}", type_of(*v)));
    value = v->get<bool>();
  }
  void field(const char* key, std::string& value) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_string()) return bad(key, fmt::format("must be a string, not {}", type_of(*v)));
    value = v->get<std::string>();
  }
  void choice(const char* key, std::string& value, const std::vector<std::string>& choices) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_string())
      return bad(key,
                 fmt::format("must be one of \"{}\", not {}", fmt::join(choices, "\", \""), type_of(*v)));
    const auto s = v->get<std::string>();
    for (const auto& c : choices)
      if (c == s) {
        value = s;
        return;
      }
    bad(key, fmt::format("= \"{}\" is not one of {}", s, fmt::join(choices, ", ")));
  }
  void field(const char* key, std::vector<double>& value, Bounds bounds) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_array()) return bad(key, fmt::format("must be an array of numbers, not {}", type_of(*v)));
    std::vector<double> out;
    for (const auto& e : *v) {
      if (!e.is_number())
        return bad(key, fmt::format("must be an array of numbers, not one holding {}", type_of(e)));
      const double d = e.get<double>();
      if (!std::isfinite(d) || d < bounds.min || d > bounds.max)
        return bad(key, fmt::format("has {}, out of range: expected {}", e.dump(),
                                    expected_range("numbers", bounds)));
      out.push_back(d);
    }
    value = std::move(out);
  }
  void object(const char* key, const std::function<void(FieldVisitor&)>& body) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_object()) return bad(key, fmt::format("must be an object, not {}", type_of(*v)));
    JsonReader sub(*v, qualified(key), problems_);
    body(sub);
    sub.report_unknown();
  }
  void check(bool ok, const char* key, const std::string& expected) override {
    if (!ok && !bad_.count(key)) bad(key, expected);
  }

  void report_unknown() {
    if (!j_.is_object()) return;
    for (const auto& [k, _] : j_.items())
      if (!known_.count(k)) unknown_.push_back(qualified(k.c_str()));
    if (!unknown_.empty())
      problems_.push_back(
          fmt::format("unknown key{} {}", unknown_.size() > 1 ? "s" : "", fmt::join(unknown_, ", ")));
  }

 private:
  const nlohmann::json* take(const char* key) {
    known_.insert(key);
    if (!j_.is_object()) return nullptr;
    auto it = j_.find(key);
    return it == j_.end() ? nullptr : &*it;
  }
  void bad(const char* key, const std::string& what) {
    bad_.insert(key);
    problems_.push_back(fmt::format("\"{}\" {}", qualified(key), what));
  }
  std::string qualified(const char* key) const { return path_.empty() ? key : path_ + "." + key; }

  const nlohmann::json& j_;
  std::string path_;
  std::vector<std::string>& problems_;
  std::set<std::string> known_;
  std::set<std::string> bad_;  // keys already reported: a cross-field check does not repeat them
  std::vector<std::string> unknown_;
};

class JsonWriter final : public FieldVisitor {
 public:
  explicit JsonWriter(nlohmann::json& out) : out_(out) { out_ = nlohmann::json::object(); }
  void field(const char* key, double& value, Bounds) override { out_[key] = value; }
  void field(const char* key, int& value, Bounds) override { out_[key] = value; }
  void field(const char* key, bool& value) override { out_[key] = value; }
  void field(const char* key, std::string& value) override { out_[key] = value; }
  void choice(const char* key, std::string& value, const std::vector<std::string>&) override {
    out_[key] = value;
  }
  void field(const char* key, std::vector<double>& value, Bounds) override { out_[key] = value; }
  void object(const char* key, const std::function<void(FieldVisitor&)>& body) override {
    nlohmann::json sub;
    JsonWriter w(sub);
    body(w);
    out_[key] = std::move(sub);
  }

 private:
  nlohmann::json& out_;
};

}  // namespace

Result<void> apply_json(const nlohmann::json& j, const std::function<void(FieldVisitor&)>& describe_fn,
                        const std::string& context) {
  if (!j.is_object()) return fail(ErrorCode::Config, context + ": the config must be a JSON object");
  std::vector<std::string> problems;
  JsonReader reader(j, "", problems);
  describe_fn(reader);
  reader.report_unknown();
  if (!problems.empty())
    return fail(ErrorCode::Config, fmt::format("{}: {}", context, fmt::join(problems, "; ")));
  return {};
}

nlohmann::json fields_to_json(const std::function<void(FieldVisitor&)>& describe_fn) {
  nlohmann::json out;
  JsonWriter writer(out);
  describe_fn(writer);
  return out;
}

Result<nlohmann::json> read_json_file(const std::filesystem::path& path) {
  // Checked before opening: a folder reads as an I/O error deep in the parser, a FIFO blocks.
  if (auto c = check_input_file(path); !c) return tl::unexpected(c.error());
  std::ifstream in(path, std::ios::binary);
  if (!in)
    return fail(ErrorCode::FileNotFound, path.string() + ": cannot open the file: " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) return fail(ErrorCode::Io, path.string() + ": reading failed part way");
  // nlohmann keeps the last of repeated keys; a repeated key is almost always an edit that
  // meant to replace the first one, so it is refused rather than guessed.
  std::vector<std::set<std::string>> open_objects;
  std::string repeated;
  const nlohmann::json::parser_callback_t no_repeats = [&](int, nlohmann::json::parse_event_t event,
                                                           nlohmann::json& parsed) {
    using Event = nlohmann::json::parse_event_t;
    if (event == Event::object_start) open_objects.emplace_back();
    if (event == Event::object_end && !open_objects.empty()) open_objects.pop_back();
    if (event == Event::key && !open_objects.empty() &&
        !open_objects.back().insert(parsed.get<std::string>()).second && repeated.empty())
      repeated = parsed.get<std::string>();
    return true;
  };
  try {
    auto j = nlohmann::json::parse(text.str(), no_repeats, true, /*ignore_comments=*/true);
    if (!repeated.empty())
      return fail(ErrorCode::Config,
                  fmt::format("{}: the key \"{}\" appears twice in one object", path.string(), repeated));
    return j;
  } catch (const nlohmann::json::parse_error& e) {
    // e.what() is "[json.exception.parse_error.101] parse error at line 3, column 5: syntax error ...":
    // keep the position and the reason, not the library's tag.
    std::string why = e.what();
    if (const auto at = why.find(" at line "); at != std::string::npos)
      why = why.substr(at + 4);
    else if (const auto tag = why.find("] "); tag != std::string::npos)
      why = why.substr(tag + 2);
    return fail(ErrorCode::Config, path.string() + ": not valid JSON: " + why);
  } catch (const std::exception& e) {
    return fail(ErrorCode::Config, path.string() + ": cannot be read as JSON");
  }
}

Result<void> write_json_file(const nlohmann::json& j, const std::filesystem::path& path) {
  return write_file_atomic(path, j.dump(2) + '\n');
}

}  // namespace moldcell::core
