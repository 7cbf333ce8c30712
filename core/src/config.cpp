#include <moldcell/core/config.hpp>

#include <moldcell/core/atomic_file.hpp>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace moldcell::core {
namespace {

std::string format_bounds(Bounds b) {
  return fmt::format("[{}, {}]", b.min, b.max);
}

// Reads values from a JSON object into the described fields, collecting every problem.
class JsonReader final : public FieldVisitor {
 public:
  JsonReader(const nlohmann::json& j, std::string path, std::vector<std::string>& problems)
      : j_(j), path_(std::move(path)), problems_(problems) {}

  void field(const char* key, double& value, Bounds bounds) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_number()) return bad(key, "must be a number");
    const double d = v->get<double>();
    if (!std::isfinite(d) || d < bounds.min || d > bounds.max)
      return bad(key, fmt::format("= {} is outside {}", d, format_bounds(bounds)));
    value = d;
  }
  void field(const char* key, int& value, Bounds bounds) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_number_integer()) return bad(key, "must be a whole number");
    const auto d = v->get<long long>();
    if (static_cast<double>(d) < bounds.min || static_cast<double>(d) > bounds.max)
      return bad(key, fmt::format("= {} is outside {}", d, format_bounds(bounds)));
    value = static_cast<int>(d);
  }
  void field(const char* key, bool& value) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_boolean()) return bad(key, "must be true or false");
    value = v->get<bool>();
  }
  void field(const char* key, std::string& value) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_string()) return bad(key, "must be a string");
    value = v->get<std::string>();
  }
  void choice(const char* key, std::string& value, const std::vector<std::string>& choices) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_string()) return bad(key, "must be a string");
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
    if (!v->is_array()) return bad(key, "must be an array of numbers");
    std::vector<double> out;
    for (const auto& e : *v) {
      if (!e.is_number()) return bad(key, "must be an array of numbers");
      const double d = e.get<double>();
      if (!std::isfinite(d) || d < bounds.min || d > bounds.max)
        return bad(key, fmt::format("has {} outside {}", d, format_bounds(bounds)));
      out.push_back(d);
    }
    value = std::move(out);
  }
  void object(const char* key, const std::function<void(FieldVisitor&)>& body) override {
    const auto* v = take(key);
    if (!v) return;
    if (!v->is_object()) return bad(key, "must be an object");
    JsonReader sub(*v, qualified(key), problems_);
    body(sub);
    sub.report_unknown();
  }

  void report_unknown() {
    if (!j_.is_object()) return;
    for (const auto& [k, _] : j_.items())
      if (!known_.count(k)) unknown_.push_back(qualified(k.c_str()));
    if (!unknown_.empty())
      problems_.push_back(fmt::format("unknown key{} {}", unknown_.size() > 1 ? "s" : "", fmt::join(unknown_, ", ")));
  }

 private:
  const nlohmann::json* take(const char* key) {
    known_.insert(key);
    if (!j_.is_object()) return nullptr;
    auto it = j_.find(key);
    return it == j_.end() ? nullptr : &*it;
  }
  void bad(const char* key, const std::string& what) {
    problems_.push_back(fmt::format("\"{}\" {}", qualified(key), what));
  }
  std::string qualified(const char* key) const { return path_.empty() ? key : path_ + "." + key; }

  const nlohmann::json& j_;
  std::string path_;
  std::vector<std::string>& problems_;
  std::set<std::string> known_;
  std::vector<std::string> unknown_;
};

class JsonWriter final : public FieldVisitor {
 public:
  explicit JsonWriter(nlohmann::json& out) : out_(out) { out_ = nlohmann::json::object(); }
  void field(const char* key, double& value, Bounds) override { out_[key] = value; }
  void field(const char* key, int& value, Bounds) override { out_[key] = value; }
  void field(const char* key, bool& value) override { out_[key] = value; }
  void field(const char* key, std::string& value) override { out_[key] = value; }
  void choice(const char* key, std::string& value, const std::vector<std::string>&) override { out_[key] = value; }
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
  if (!problems.empty()) return fail(ErrorCode::Config, fmt::format("{}: {}", context, fmt::join(problems, "; ")));
  return {};
}

nlohmann::json fields_to_json(const std::function<void(FieldVisitor&)>& describe_fn) {
  nlohmann::json out;
  JsonWriter writer(out);
  describe_fn(writer);
  return out;
}

Result<nlohmann::json> read_json_file(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return fail(ErrorCode::FileNotFound, path.string() + ": cannot open the config file");
  try {
    return nlohmann::json::parse(in, nullptr, true, /*ignore_comments=*/true);
  } catch (const nlohmann::json::parse_error& e) {
    return fail(ErrorCode::Config, path.string() + ": not valid JSON (" + e.what() + ")");
  }
}

Result<void> write_json_file(const nlohmann::json& j, const std::filesystem::path& path) {
  return write_file_atomic(path, j.dump(2) + '\n');
}

}  // namespace moldcell::core
