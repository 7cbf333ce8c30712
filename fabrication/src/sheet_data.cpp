// Reading plan.json, the G-code headers and the material profiles for the casting sheet.

#include "sheet_data.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <system_error>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>

namespace moldcell::fabrication::sheet {
namespace {

using nlohmann::json;

// A key of plan.json that is missing or of the wrong type; caught in read_plan and turned into
// a Parse error naming the key (it never leaves this file).
struct MissingKey {
  std::string path;
  std::string expected;
};

// A value of plan.json that is there but wrong, with the whole sentence; caught in read_plan.
struct BadValue {
  std::string message;
};

const json& at(const json& j, const std::string& path, const char* key) {
  if (!j.is_object() || !j.contains(key)) throw MissingKey{path + "." + key, "present"};
  return j[key];
}

double number(const json& j, const std::string& path, const char* key) {
  const json& v = at(j, path, key);
  if (!v.is_number() || !std::isfinite(v.get<double>())) throw MissingKey{path + "." + key, "a number"};
  return v.get<double>();
}

std::string text(const json& j, const std::string& path, const char* key) {
  const json& v = at(j, path, key);
  if (!v.is_string()) throw MissingKey{path + "." + key, "a string"};
  return v.get<std::string>();
}

bool flag(const json& j, const std::string& path, const char* key) {
  const json& v = at(j, path, key);
  if (!v.is_boolean()) throw MissingKey{path + "." + key, "true or false"};
  return v.get<bool>();
}

core::Vec3 vec(const json& v, const std::string& path) {
  if (!v.is_array() || v.size() != 3 || !v[0].is_number() || !v[1].is_number() || !v[2].is_number())
    throw MissingKey{path, "three numbers"};
  const core::Vec3 p{v[0].get<double>(), v[1].get<double>(), v[2].get<double>()};
  if (!core::is_finite(p)) throw MissingKey{path, "three finite numbers"};
  return p;
}

core::Vec3 vec(const json& j, const std::string& path, const char* key) {
  return vec(at(j, path, key), path + "." + key);
}

const json& array(const json& j, const std::string& path, const char* key) {
  const json& v = at(j, path, key);
  if (!v.is_array()) throw MissingKey{path + "." + key, "an array"};
  return v;
}

Cast cast(const json& j, const std::string& path) {
  return {number(j, path, "volume_ml"), number(j, path, "mass_g"), number(j, path, "part_a_g"),
          number(j, path, "part_b_g"), number(j, path, "mix_g")};
}

Pour pour(const json& j, const std::string& path) {
  Pour p;
  p.direction = core::normalized(vec(j, path, "direction"));
  p.tilt_axis = core::normalized(vec(j, path, "tilt_axis"));
  p.tilt_deg = number(j, path, "tilt_deg");
  p.pour_point_mm = vec(j, path, "pour_point_mm");
  const json& traps = array(j, path, "trapped_air");
  for (std::size_t i = 0; i < traps.size(); ++i) {
    const std::string tp = fmt::format("{}.trapped_air[{}]", path, i);
    AirTrap t;
    t.position_mm = vec(traps[i], tp, "position_mm");
    t.relevance_mm2 = number(traps[i], tp, "relevance_mm2");
    const json& vent = at(traps[i], tp, "vent");
    t.vent = vent.is_number_integer() ? vent.get<int>() : -1;
    p.traps.push_back(t);
  }
  return p;
}

std::vector<std::string> strings(const json& j, const std::string& path, const char* key) {
  std::vector<std::string> out;
  if (!j.contains(key)) return out;
  const json& a = array(j, path, key);
  for (const auto& s : a)
    if (s.is_string()) out.push_back(s.get<std::string>());
  return out;
}

// plan.json's materials.<kind>: a whole profile under the keys of configs/materials/*.json, read
// with the profile reader (bounds, unknown keys), of that kind and of the material that
// mold.quantities names.
Material plan_material(const json& materials, const char* kind, const std::string& name) {
  const std::string path = fmt::format("materials.{}", kind);
  auto profile = core::read_config<core::CastingMaterialProfile>(at(materials, "materials", kind), path);
  if (!profile) throw BadValue{profile.error().message};
  if (profile->kind != kind)
    throw BadValue{fmt::format("{}.kind is \"{}\", expected \"{}\"", path, profile->kind, kind)};
  if (profile->name != name)
    throw BadValue{fmt::format("{}.name is \"{}\" but mold.quantities.{}_material is \"{}\"", path,
                               profile->name, kind, name)};
  return {name, *profile, "plan.json"};
}

SheetData parse_plan(const json& plan, const std::filesystem::path& plan_dir) {
  SheetData d;
  d.plan_dir = plan_dir;
  d.model_file = text(plan, "plan", "model");
  if (plan.contains("printer") && plan["printer"].is_string())
    d.plan_printer = plan["printer"].get<std::string>();
  const json& m = at(plan, "plan", "mold");
  const std::string mp = "mold";
  d.lift_axis = core::normalized(vec(m, mp, "lift_axis"));

  const json& parts = array(m, mp, "parts");
  for (std::size_t i = 0; i < parts.size(); ++i) {
    const std::string pp = fmt::format("mold.parts[{}]", i);
    const json& pj = parts[i];
    Part p;
    p.name = text(pj, pp, "name");
    p.file = text(pj, pp, "file");
    p.volume_mm3 = number(pj, pp, "volume_mm3");
    p.printed = flag(pj, pp, "printed");
    p.bbox_mm.extend(vec(at(pj, pp, "bbox_mm"), pp + ".bbox_mm", "min"));
    p.bbox_mm.extend(vec(at(pj, pp, "bbox_mm"), pp + ".bbox_mm", "max"));
    if (pj.contains("print") && pj["print"].is_object()) {
      const json& pr = pj["print"];
      const std::string prp = pp + ".print";
      p.fits = flag(pr, prp, "fits");
      const json& rows = array(pr, prp, "rotation_rows");
      if (rows.size() != 3) throw MissingKey{prp + ".rotation_rows", "three rows"};
      for (int r = 0; r < 3; ++r)
        p.rotation_rows[r] = vec(rows[r], fmt::format("{}.rotation_rows[{}]", prp, r));
      p.offset_mm = vec(pr, prp, "offset_mm");
      p.print_size_mm = vec(at(pr, prp, "bbox_mm"), prp + ".bbox_mm", "size");
      p.print_bbox_mm.extend(vec(at(pr, prp, "bbox_mm"), prp + ".bbox_mm", "min"));
      p.print_bbox_mm.extend(vec(at(pr, prp, "bbox_mm"), prp + ".bbox_mm", "max"));
    } else if (p.printed) {
      throw MissingKey{pp + ".print", "present for a printed part"};
    }
    d.parts.push_back(std::move(p));
  }

  const json& channels = array(m, mp, "channels");
  for (std::size_t i = 0; i < channels.size(); ++i) {
    const std::string cp = fmt::format("mold.channels[{}]", i);
    Channel c;
    c.kind = text(channels[i], cp, "kind");
    const json& container = at(channels[i], cp, "container");
    c.container = container.is_number_integer() ? container.get<int>() : -1;
    c.start_mm = vec(channels[i], cp, "start_mm");
    c.end_mm = vec(channels[i], cp, "end_mm");
    c.diameter_mm = number(channels[i], cp, "diameter_mm");
    d.channels.push_back(c);
  }

  const json& pieces = array(m, mp, "silicone_pieces");
  if (pieces.size() != 2) throw MissingKey{"mold.silicone_pieces", "two pieces"};
  std::vector<json> cuts;
  if (m.contains("handle_cuts") && m["handle_cuts"].is_array())
    cuts = m["handle_cuts"].get<std::vector<json>>();
  for (std::size_t i = 0; i < pieces.size(); ++i) {
    const std::string sp = fmt::format("mold.silicone_pieces[{}]", i);
    SiliconePiece s;
    s.piece = static_cast<int>(number(pieces[i], sp, "piece"));
    s.file = text(pieces[i], sp, "file");
    s.cast = cast(pieces[i], sp);
    if (i < cuts.size() && cuts[i].contains("slits_at_mm") && cuts[i]["slits_at_mm"].is_array())
      for (std::size_t k = 0; k < cuts[i]["slits_at_mm"].size(); ++k)
        s.slits_mm.push_back(
            vec(cuts[i]["slits_at_mm"][k], fmt::format("mold.handle_cuts[{}].slits_at_mm[{}]", i, k)));
    d.pieces.push_back(std::move(s));
  }

  const json& pours = at(m, mp, "pour");
  d.resin_pour = pour(at(pours, "mold.pour", "resin"), "mold.pour.resin");
  const json& sp = array(pours, "mold.pour", "silicone");
  if (sp.size() != 2) throw MissingKey{"mold.pour.silicone", "two pour plans"};
  for (int i = 0; i < 2; ++i) d.silicone_pours[i] = pour(sp[i], fmt::format("mold.pour.silicone[{}]", i));

  const json& q = at(m, mp, "quantities");
  d.model_volume_ml = number(q, "mold.quantities", "model_volume_ml");
  d.silicone_total_ml = number(q, "mold.quantities", "silicone_total_ml");
  d.resin = cast(at(q, "mold.quantities", "resin"), "mold.quantities.resin");
  d.silicone_material.name = text(q, "mold.quantities", "silicone_material");
  d.resin_material.name = text(q, "mold.quantities", "resin_material");
  // Written by `moldcell plan` since plan.json carries its materials; older plans name them only.
  if (plan.contains("materials")) {
    const json& materials = plan["materials"];
    if (!materials.is_object()) throw MissingKey{"materials", "an object"};
    d.silicone_material = plan_material(materials, "silicone", d.silicone_material.name);
    d.resin_material = plan_material(materials, "resin", d.resin_material.name);
  }

  if (m.contains("checks") && m["checks"].is_object()) {
    const json& c = m["checks"];
    if (c.contains("pass") && c["pass"].is_boolean()) d.checks_pass = c["pass"].get<bool>();
    d.check_failures = strings(c, "mold.checks", "failures");
  }
  d.plan_warnings = strings(m, mp, "warnings");
  return d;
}

// A number after `prefix` at the start of `line` (blanks after the prefix allowed), or nothing.
std::optional<double> number_after(std::string_view line, std::string_view prefix) {
  if (line.substr(0, prefix.size()) != prefix) return std::nullopt;
  std::string_view rest = line.substr(prefix.size());
  while (!rest.empty() && rest.front() == ' ') rest.remove_prefix(1);
  double v = 0;
  const auto r = std::from_chars(rest.data(), rest.data() + rest.size(), v);
  if (r.ec != std::errc{} || !std::isfinite(v)) return std::nullopt;
  return v;
}

std::string_view trimmed(std::string_view s) {
  while (!s.empty() && (s.back() == '\r' || s.back() == ' ')) s.remove_suffix(1);
  while (!s.empty() && s.front() == ' ') s.remove_prefix(1);
  return s;
}

}  // namespace

core::Vec3 Pour::tilted_up() const {
  // Rodrigues' rotation of `direction` about the unit `tilt_axis`.
  const double a = tilt_deg * M_PI / 180.0;
  const core::Vec3& k = tilt_axis;
  const core::Vec3& v = direction;
  return core::normalized(v * std::cos(a) + core::cross(k, v) * std::sin(a) +
                          k * (core::dot(k, v) * (1 - std::cos(a))));
}

const Part* SheetData::part(const std::string& name) const {
  for (const auto& p : parts)
    if (p.name == name) return &p;
  return nullptr;
}

core::Result<SheetData> read_plan(const std::filesystem::path& plan_dir) {
  const auto file = plan_dir / "plan.json";
  if (auto c = core::check_input_file(file); !c) return tl::unexpected(c.error());
  auto j = core::read_json_file(file);
  if (!j) return tl::unexpected(j.error());
  try {
    SheetData d = parse_plan(*j, plan_dir);
    // The model path is as `moldcell plan` was given it: relative to where it ran, or absolute; a
    // results folder may hold the model beside the plan folder or in it.
    std::error_code ec;
    for (const auto& candidate : {d.model_file, plan_dir / d.model_file, plan_dir / d.model_file.filename(),
                                  plan_dir.parent_path() / d.model_file.filename()})
      if (std::filesystem::is_regular_file(candidate, ec)) {
        d.model_path = candidate;
        break;
      }
    return d;
  } catch (const MissingKey& k) {
    if (!j->contains("mold"))
      return core::fail(
          core::ErrorCode::Parse,
          fmt::format("{}: has no mold stage (plan it with `moldcell plan --stage mold`)", file.string()));
    return core::fail(core::ErrorCode::Parse,
                      fmt::format("{}: {} must be {}", file.string(), k.path, k.expected));
  } catch (const BadValue& b) {
    return core::fail(core::ErrorCode::Parse, fmt::format("{}: {}", file.string(), b.message));
  }
}

core::Result<GcodeSummary> read_gcode_summary(const std::filesystem::path& file) {
  if (auto c = core::check_input_file(file); !c) return tl::unexpected(c.error());
  std::ifstream in(file, std::ios::binary);
  if (!in)
    return core::fail(core::ErrorCode::FileNotFound, fmt::format("{}: cannot be opened", file.string()));
  // The header is in the first lines and the trailer in the last ones: read 64 KiB of each.
  constexpr std::streamoff kChunk = 64 * 1024;
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  auto read_at = [&](std::streamoff from, std::streamoff n) {
    std::string s(static_cast<std::size_t>(n), '\0');
    in.seekg(from);
    in.read(s.data(), n);
    s.resize(static_cast<std::size_t>(in.gcount()));
    return s;
  };
  std::string head = read_at(0, std::min(size, kChunk));
  std::string tail =
      size > kChunk ? read_at(std::max(kChunk, size - kChunk), std::min(kChunk, size - kChunk)) : "";
  if (in.bad()) return core::fail(core::ErrorCode::Io, fmt::format("{}: reading failed", file.string()));

  GcodeSummary g;
  g.file = file;
  bool have_time = false, have_filament = false;
  auto scan = [&](const std::string& chunk) -> core::Result<void> {
    std::size_t pos = 0;
    while (pos < chunk.size()) {
      std::size_t end = chunk.find('\n', pos);
      if (end == std::string::npos) end = chunk.size();
      const std::string_view line = trimmed(std::string_view(chunk).substr(pos, end - pos));
      pos = end + 1;
      if (line.empty() || line.front() != ';') continue;
      if (line.substr(0, 6) == ";TIME:") {
        auto v = number_after(line, ";TIME:");
        if (!v)
          return core::fail(core::ErrorCode::Parse, fmt::format("{}: cannot read '{}'", file.string(), line));
        g.print_time_s = *v;
        have_time = true;
      } else if (line.substr(0, 15) == ";Filament used:") {
        auto v = number_after(line, ";Filament used:");
        if (!v)
          return core::fail(core::ErrorCode::Parse, fmt::format("{}: cannot read '{}'", file.string(), line));
        g.filament_m = *v;
        have_filament = true;
      } else if (auto layers = number_after(line, ";LAYER_COUNT:")) {
        g.layers = static_cast<int>(*layers);
      } else if (auto grams = number_after(line, "; filament used [g] =")) {
        g.filament_g = *grams;
      } else if (line.substr(0, 12) == "; printer = ") {
        g.printer = std::string(trimmed(line.substr(12)));
      } else if (line.substr(0, 13) == "; filament = ") {
        g.filament = std::string(trimmed(line.substr(13)));
      }
    }
    return {};
  };
  if (auto r = scan(head); !r) return tl::unexpected(r.error());
  if (auto r = scan(tail); !r) return tl::unexpected(r.error());
  if (!have_time || !have_filament)
    return core::fail(
        core::ErrorCode::Parse,
        fmt::format("{}: has no ;TIME: and ;Filament used: header (slice it with `moldcell slice`)",
                    file.string()));
  return g;
}

core::Result<void> attach_gcode(SheetData& data, const std::filesystem::path& dir) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec))
    return core::fail(core::ErrorCode::FileNotFound,
                      fmt::format("{}: is not a folder of G-code files", dir.string()));
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec))
    if (e.path().extension() == ".gcode") files.push_back(e.path());
  if (ec)
    return core::fail(core::ErrorCode::Io,
                      fmt::format("{}: cannot be listed: {}", dir.string(), ec.message()));
  std::sort(files.begin(), files.end());
  for (const auto& f : files) {
    auto it = std::find_if(data.parts.begin(), data.parts.end(),
                           [&](const Part& p) { return p.printed && p.name == f.stem().string(); });
    if (it == data.parts.end()) {
      data.gcode_unmatched.push_back(f.filename().string());
      continue;
    }
    auto g = read_gcode_summary(f);
    if (!g) return tl::unexpected(g.error());
    it->gcode = std::move(*g);
  }
  return {};
}

core::Result<void> attach_materials(SheetData& data, const std::filesystem::path& silicone,
                                    const std::filesystem::path& resin) {
  auto attach = [&data](Material& m, const std::filesystem::path& file,
                        const char* kind) -> core::Result<void> {
    if (file.empty()) return {};
    if (auto c = core::check_input_file(file); !c) return tl::unexpected(c.error());
    auto loaded = core::load_material_profile(file);
    if (!loaded) return tl::unexpected(loaded.error());
    const auto* cast = std::get_if<core::CastingMaterialProfile>(&*loaded);
    if (!cast || cast->kind != kind)
      return core::fail(core::ErrorCode::Config, fmt::format("{}: is not a {} profile", file.string(), kind));
    if (cast->name != m.name)
      return core::fail(
          core::ErrorCode::Config,
          fmt::format("{}: is \"{}\", but the plan was made for \"{}\" (plan it again with this "
                      "profile, or give the plan's)",
                      file.string(), cast->name, m.name));
    // Same material, other figures: pot life and cure time are the file's, but the masses on the
    // sheet were computed from the plan's density, mix ratio and waste allowance.
    if (m.profile) {
      std::vector<std::string> differ;
      if (cast->density_g_cm3 != m.profile->density_g_cm3) differ.push_back("density_g_cm3");
      if (cast->mix_ratio_a_per_b != m.profile->mix_ratio_a_per_b) differ.push_back("mix_ratio_a_per_b");
      if (cast->waste_percent != m.profile->waste_percent) differ.push_back("waste_percent");
      if (!differ.empty())
        data.material_warnings.push_back(fmt::format(
            "{}: its {} differ from the {} profile the plan was made with: the masses on the sheet are "
            "the plan's. Plan it again with this profile for masses that match it.",
            file.string(), fmt::join(differ, ", "), kind));
    }
    m.profile = *cast;
    m.source = file.string();
    return {};
  };
  if (auto r = attach(data.silicone_material, silicone, "silicone"); !r) return r;
  if (auto r = attach(data.resin_material, resin, "resin"); !r) return r;
  // A plan.json from before it carried its materials: `moldcell plan` without --silicone/--resin
  // used core's built-in profiles, recognised by their names.
  for (auto [m, builtin] : {std::pair{&data.silicone_material, core::default_silicone()},
                            std::pair{&data.resin_material, core::default_resin()}})
    if (!m->profile && m->name == builtin.name) {
      m->profile = builtin;
      m->source = "built-in default";
    }
  return {};
}

}  // namespace moldcell::fabrication::sheet
