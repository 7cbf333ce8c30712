// moldcell run MODEL [--workcell FILE] [--config FILE] [-o DIR] [--repair] [--force]: the whole job
// (issue 11). Inspect (and repair) → plan the mold → slice each printed part for the printer it
// is assigned to → casting sheet → print every part on the workcell; a results page links it all.
//
// The results folder DIR:
//   plan/       the planner's files (plan.json, the parts' STL, assembly.ply, ...)
//   gcode/      <part>.gcode for every printed part
//   sheet/      casting_sheet.html, .md, .json and its pictures
//   pictures/   a PNG of every part and of the assembly, for index.html
//   workcell/   workcell.json (the printers and one job per part), journal.sqlite, status.json,
//               records/run-<n>/<printer>.jsonl (the simulators' print records)
//   run_config.json  the resolved planner and slicer settings
//   index.html  the front page
// plan/, gcode/ and sheet/ each hold a stage_key.json (run_stages.hpp): the digest of that stage's
// inputs and resolved config, written when the stage is complete. A stage whose key is unchanged
// is reused; the print stage resumes from the workcell journal, which a re-slice starts afresh.

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>
#include <moldcell/core/mesh_io.hpp>
#include <moldcell/core/profiles.hpp>
#include <moldcell/core/validate.hpp>
#include <moldcell/devices/workcell.hpp>
#include <moldcell/fabrication/casting_sheet.hpp>
#include <moldcell/fabrication/slicer.hpp>
#include <moldcell/planner/plan.hpp>
#include <moldcell/sim/simulator.hpp>

#include "common.hpp"
#include "embedded_configs.hpp"
#include "run_assign.hpp"
#include "run_index.hpp"
#include "run_plan.hpp"
#include "run_slice.hpp"
#include "run_stages.hpp"
#include "run_workcell.hpp"

namespace moldcell::app {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

/// Bumped when a stage's outputs change for the same inputs (a new planner or slicer), so that
/// a newer moldcell does not reuse an older one's results.
constexpr const char* pipeline_version = "moldcell 0.1.0 run 2";

struct RunOptions {
  std::string model;
  std::string workcell;
  std::string config;
  std::string output_dir;
  std::string silicone, resin;
  bool repair = false;
  bool force = false;
  bool no_print = false;
  bool reprint = false;
};

/// The settings of `run --config FILE`: {"planner": {...}, "slicer": {...}}, each section the
/// keys of configs/planner.json and configs/slicer.json.
struct RunConfig {
  planner::PlanParams planner;
  fabrication::SliceParams slicer;
};

core::Result<RunConfig> load_run_config(const std::string& path) {
  RunConfig c;
  if (path.empty()) return c;
  auto j = core::read_json_file(path);
  if (!j) return tl::unexpected(j.error());
  if (!j->is_object())
    return core::fail(core::ErrorCode::Config,
                      path + ": must be a JSON object with \"planner\" and/or \"slicer\" sections");
  std::vector<std::string> unknown;
  for (const auto& [k, _] : j->items())
    if (k != "planner" && k != "slicer") unknown.push_back("\"" + k + "\"");
  if (!unknown.empty())
    return core::fail(core::ErrorCode::Config,
                      fmt::format("{}: unknown key{} {} (known: \"planner\", \"slicer\")", path,
                                  unknown.size() == 1 ? "" : "s", fmt::join(unknown, ", ")));
  if (j->contains("planner")) {
    auto p = core::read_config<planner::PlanParams>((*j)["planner"], path + ": planner");
    if (!p) return tl::unexpected(p.error());
    c.planner = *p;
  }
  if (j->contains("slicer")) {
    auto s = core::read_config<fabrication::SliceParams>((*j)["slicer"], path + ": slicer");
    if (!s) return tl::unexpected(s.error());
    c.slicer = *s;
  }
  return c;
}

/// A printer of the run's workcell with the filament it prints.
struct RunPrinter {
  json entry;  ///< its workcell-file entry, paths absolute
  std::string name;
  core::PrinterProfile profile;
  core::FilamentProfile filament;
  devices::WorkcellPrinter printer;  ///< as the workcell reads it (for its fit check)
};

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

core::Result<core::FilamentProfile> embedded_filament(const std::string& name, const std::string& where) {
  for (const std::string_view text : {embedded::materials_pla_json, embedded::materials_petg_json}) {
    auto f = core::read_config<core::FilamentProfile>(json::parse(text), "embedded filament");
    if (!f) return tl::unexpected(f.error());
    if (lower(f->name) == lower(name)) return *f;
  }
  return core::fail(core::ErrorCode::Config,
                    fmt::format("{}: \"material\" {} is no filament moldcell knows (PLA, PETG); name a "
                                "filament profile file instead (configs/materials/*.json)",
                                where, name));
}

/// The embedded default: two simulated printers from the shipped profiles (Creality Ender-3,
/// Ultimaker S5) in PLA, at a fast time scale, whose profiles are written into `cell_dir`. (The
/// Prusa MK3S is not among them: its start G-code purges at Y = -3 mm, inside the profile's
/// travel_margin_mm, and the workcell's fit check does not allow for that margin yet.)
core::Result<std::vector<json>> default_printers(const fs::path& cell_dir) {
  const std::pair<const char*, std::string_view> files[] = {
      {"creality_ender3.json", embedded::printers_creality_ender3_json},
      {"ultimaker_s5.json", embedded::printers_ultimaker_s5_json},
      {"pla.json", embedded::materials_pla_json}};
  for (const auto& [name, text] : files)
    if (auto w = core::write_file_atomic(cell_dir / name, text); !w) return tl::unexpected(w.error());
  const json sim{{"time_scale", 1000}, {"pace_baud", true}, {"link_time_scale", 100}};
  std::vector<json> out;
  for (const auto& [name, profile] :
       {std::pair{"ender3", "creality_ender3.json"}, std::pair{"s5", "ultimaker_s5.json"}})
    out.push_back({{"name", name},
                   {"sim", sim},
                   {"profile", profile},  // beside workcell.json, which resolves it
                   {"material", "pla.json"},
                   {"continuous", true},
                   {"temperature_interval_s", 0}});
  return out;
}

/// The printers of a workcell file, with "profile" and a "material" file made absolute (they are
/// relative to that file); its "jobs" and "journal" are not used: the run has its own.
core::Result<std::vector<json>> file_printers(const fs::path& file) {
  auto j = core::read_json_file(file);
  if (!j) return tl::unexpected(j.error());
  if (!j->is_object() || !j->contains("printers") || !(*j)["printers"].is_array() || (*j)["printers"].empty())
    return core::fail(core::ErrorCode::Config, file.string() + ": \"printers\" must be a non-empty array");
  const fs::path base = file.has_parent_path() ? file.parent_path() : fs::path(".");
  std::vector<json> out;
  for (json entry : (*j)["printers"]) {
    if (!entry.is_object())
      return core::fail(core::ErrorCode::Config, file.string() + ": a printer is no object");
    for (const char* key : {"profile", "material"})
      if (entry.contains(key) && entry[key].is_string()) {
        const std::string v = entry[key].get<std::string>();
        const bool is_file =
            key == std::string("profile") || (v.size() > 5 && v.substr(v.size() - 5) == ".json");
        if (is_file && !fs::path(v).is_absolute())
          entry[key] = fs::absolute(base / v).lexically_normal().string();
      }
    out.push_back(entry);
  }
  return out;
}

/// A workcell file: the printers, one job per G-code file pinned to its printer, the journal
/// beside it.
json workcell_json(const std::vector<json>& printers,
                   const std::vector<std::pair<std::string, std::string>>& jobs) {
  json cell{{"name", "moldcell run"},
            {"journal", "journal.sqlite"},
            {"printers", printers},
            {"jobs", json::array()}};
  for (const auto& [part, printer] : jobs)
    cell["jobs"].push_back({{"name", part}, {"gcode", "../gcode/" + part + ".gcode"}, {"printer", printer}});
  return cell;
}

/// The run's printers: validated through the workcell reader (unknown keys, ports, profiles),
/// each with its filament profile.
core::Result<std::vector<RunPrinter>> load_printers(const std::vector<json>& entries,
                                                    const fs::path& cell_dir, const std::string& source) {
  const fs::path file = cell_dir / "workcell.json";
  if (auto w = core::write_json_file(workcell_json(entries, {}), file); !w) return tl::unexpected(w.error());
  auto cell = devices::load_workcell(file);
  if (!cell) return tl::unexpected(core::Error{cell.error().code, source + ": " + cell.error().message});
  std::vector<RunPrinter> out;
  for (std::size_t i = 0; i < entries.size(); ++i) {
    RunPrinter p{entries[i], cell->printers[i].name, cell->printers[i].profile, {}, cell->printers[i]};
    const std::string where = fmt::format("{}: printer {}", source, p.name);
    const std::string material = entries[i].value("material", "");
    if (material.empty())
      return core::fail(core::ErrorCode::Config,
                        where + ": give its \"material\" (the filament loaded: \"PLA\" or a profile file)");
    // A profile file is relative to the workcell file (file_printers made a user's absolute).
    const fs::path material_file =
        fs::path(material).is_absolute() ? fs::path(material) : cell_dir / material;
    auto f = material.size() > 5 && material.substr(material.size() - 5) == ".json"
                 ? filament_profile_file(material_file.string())
                 : embedded_filament(material, where);
    if (!f) return tl::unexpected(f.error());
    p.filament = *f;
    out.push_back(std::move(p));
  }
  return out;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string duration(double s) {
  const long t = std::lround(s);
  return t >= 3600 ? fmt::format("{}h {:02}m", t / 3600, (t / 60) % 60)
                   : fmt::format("{}m {:02}s", t / 60, t % 60);
}

/// A printed part of plan.json.
struct PlanPart {
  std::string name;
  fs::path mesh;
  PartToPrint size;
};

core::Result<std::vector<PlanPart>> printed_parts(const json& plan, const fs::path& plan_dir) {
  std::vector<PlanPart> out;
  if (!plan.contains("mold") || !plan["mold"].contains("parts"))
    return core::fail(core::ErrorCode::Internal, (plan_dir / "plan.json").string() + ": has no mold parts");
  for (const auto& p : plan["mold"]["parts"]) {
    if (!p.value("printed", false)) continue;
    const auto& s = p["bbox_mm"]["size"];
    const std::string name = p["name"].get<std::string>();
    out.push_back({name,
                   plan_dir / p["file"].get<std::string>(),
                   {name,
                    {s[0].get<double>(), s[1].get<double>(), s[2].get<double>()},
                    p["volume_mm3"].get<double>()}});
  }
  return out;
}

void remove_journal(const fs::path& cell_dir) {
  std::error_code ec;
  for (const char* suffix : {"", "-wal", "-shm", "-journal"})
    fs::remove(cell_dir / (std::string("journal.sqlite") + suffix), ec);
}

/// The next unused records/run-<n> folder.
fs::path next_record_dir(const fs::path& cell_dir) {
  for (int n = 1;; ++n) {
    const fs::path d = cell_dir / "records" / fmt::format("run-{}", n);
    std::error_code ec;
    if (!fs::exists(d, ec)) return d;
  }
}

std::string rel(const fs::path& p, const fs::path& dir) {
  return p.lexically_relative(dir).generic_string();
}

/// Everything the results page and the summary need, gathered from the stage folders.
ResultsIndex build_index(const fs::path& dir, const RunOptions& opt, const json& plan,
                         const json& slice_record, const std::optional<devices::WorkcellReport>& print,
                         const std::string& status) {
  ResultsIndex index;
  index.model = fs::path(opt.model).filename().string();
  index.status = status;
  std::error_code ec;
  if (fs::exists(dir / "pictures" / "assembly.png", ec)) index.assembly_picture = "pictures/assembly.png";
  for (const char* f : {"casting_sheet.html", "casting_sheet.md", "casting_sheet.json"})
    if (fs::exists(dir / "sheet" / f, ec)) index.sheet.push_back({f, std::string("sheet/") + f});
  std::map<std::string, std::string> states;
  if (print)
    for (const auto& j : print->jobs) states[j.name] = devices::to_string(j.state);
  const json& mold = plan["mold"];
  for (const auto& p : mold["parts"]) {
    IndexPart row;
    row.name = p["name"].get<std::string>();
    row.mesh = "plan/" + p["file"].get<std::string>();
    if (fs::exists(dir / "pictures" / (row.name + ".png"), ec)) row.picture = "pictures/" + row.name + ".png";
    if (slice_record.contains("parts") && slice_record["parts"].contains(row.name)) {
      const auto& s = slice_record["parts"][row.name];
      row.gcode = "gcode/" + row.name + ".gcode";
      row.printer = s["printer"].get<std::string>();
      row.print_time_s = s["print_time_s"].get<double>();
      row.filament_g = s["filament_g"].get<double>();
      if (auto it = states.find(row.name); it != states.end()) row.state = it->second;
    }
    row.volume_ml = p.value("printed", false) ? 0 : p["volume_mm3"].get<double>() / 1000;
    index.parts.push_back(row);
  }
  if (mold.contains("quantities")) {
    const auto& q = mold["quantities"];
    index.quantities.push_back(fmt::format("silicone: {:.1f} mL in all ({})",
                                           q["silicone_total_ml"].get<double>(),
                                           q["silicone_material"].get<std::string>()));
    index.quantities.push_back(
        fmt::format("resin: {:.1f} mL = {:.1f} g ({})", q["resin"]["volume_ml"].get<double>(),
                    q["resin"]["mass_g"].get<double>(), q["resin_material"].get<std::string>()));
  }
  for (const char* f : {"plan.json", "assembly.ply", "cut_layout.ply", "volume.vtu"})
    if (fs::exists(dir / "plan" / f, ec)) index.plan.push_back({f, std::string("plan/") + f});
  if (fs::exists(dir / "model_repaired.stl", ec))
    index.plan.push_back({"model_repaired.stl", "model_repaired.stl"});
  if (fs::exists(dir / "run_config.json", ec)) index.plan.push_back({"run_config.json", "run_config.json"});
  if (fs::exists(dir / "run.json", ec)) index.plan.push_back({"run.json (stage times, reuse)", "run.json"});
  const fs::path cell_dir = dir / "workcell";
  if (fs::exists(cell_dir / "workcell.json", ec))
    index.printing.push_back({"workcell.json", "workcell/workcell.json"});
  if (fs::exists(cell_dir / "status.json", ec))
    index.printing.push_back({"status.json (the journal: every job and event)", "workcell/status.json"});
  if (fs::exists(cell_dir / "records", ec)) {
    std::vector<fs::path> records;
    for (const auto& e : fs::recursive_directory_iterator(cell_dir / "records", ec))
      if (e.path().extension() == ".jsonl") records.push_back(e.path());
    std::sort(records.begin(), records.end());
    for (const auto& r : records)
      index.printing.push_back({"print record " + rel(r, cell_dir / "records"), rel(r, dir)});
  }
  return index;
}

int run_pipeline(const RunOptions& opt) {
  const auto t_start = std::chrono::steady_clock::now();
  // Everything that can be checked before any work.
  if (auto c = core::check_input_file(opt.model); !c) return report(c.error());
  if (!opt.config.empty())
    if (auto c = core::check_input_file(opt.config); !c) return report(c.error());
  auto config = load_run_config(opt.config);
  if (!config) return report(config.error());
  if (!opt.workcell.empty())
    if (auto c = core::check_input_file(opt.workcell); !c) return report(c.error());
  auto silicone = casting_material(opt.silicone, "silicone", core::default_silicone());
  if (!silicone) return report(silicone.error());
  auto resin = casting_material(opt.resin, "resin", core::default_resin());
  if (!resin) return report(resin.error());
  const fs::path dir(opt.output_dir);
  if (auto c = core::check_output_folder(dir); !c) return report(c.error());
  const fs::path plan_dir = dir / "plan", gcode_dir = dir / "gcode", sheet_dir = dir / "sheet",
                 pictures_dir = dir / "pictures", cell_dir = dir / "workcell";
  for (const auto& d : {plan_dir, gcode_dir, sheet_dir, pictures_dir, cell_dir}) {
    std::error_code ec;
    fs::create_directories(d, ec);
    if (ec)
      return report({core::ErrorCode::InvalidArgument,
                     fmt::format("{}: cannot create the folder: {}", d.string(), ec.message())});
  }
  auto lock = FolderLock::acquire(dir);
  if (!lock) return report(lock.error());

  // The printers, before any planning: a typo in the workcell file is found at once.
  auto entries = opt.workcell.empty() ? default_printers(cell_dir) : file_printers(opt.workcell);
  if (!entries) return report(entries.error());
  auto printers = load_printers(*entries, cell_dir,
                                opt.workcell.empty() ? std::string("the default workcell") : opt.workcell);
  if (!printers) return report(printers.error());
  std::cout << fmt::format("workcell  {}: ",
                           opt.workcell.empty() ? "two simulated printers (default)" : opt.workcell);
  for (std::size_t i = 0; i < printers->size(); ++i)
    std::cout << fmt::format("{}{} ({}, {})", i ? ", " : "", (*printers)[i].name, (*printers)[i].profile.name,
                             (*printers)[i].filament.name);
  std::cout << '\n';

  const json resolved{{"planner", core::to_json(config->planner)}, {"slicer", core::to_json(config->slicer)}};
  if (auto w = core::write_json_file(resolved, dir / "run_config.json"); !w) return report(w.error());

  // Stage 1: inspect, repair, plan. The parts are checked against the largest build volume.
  const auto largest = std::max_element(printers->begin(), printers->end(), [](const auto& a, const auto& b) {
    return a.profile.bed_x_mm * a.profile.bed_y_mm * a.profile.max_z_mm <
           b.profile.bed_x_mm * b.profile.bed_y_mm * b.profile.max_z_mm;
  });
  StageKey plan_key;
  plan_key.add("version", pipeline_version);
  if (auto a = plan_key.add_file("model", opt.model); !a) return report(a.error());
  plan_key.add("repair", opt.repair ? "1" : "0");
  plan_key.add("planner", resolved["planner"].dump());
  plan_key.add("printer", core::to_json(largest->profile).dump());
  plan_key.add("silicone", core::to_json(*silicone).dump());
  plan_key.add("resin", core::to_json(*resin).dump());
  json run_report{{"model", opt.model}, {"reused", json::object()}, {"times_s", json::object()}};
  auto t0 = std::chrono::steady_clock::now();
  std::error_code ec;
  run_report["reused"]["plan"] =
      !opt.force && stage_is_current(plan_dir, plan_key.hex()) && fs::exists(plan_dir / "plan.json", ec);
  if (run_report["reused"]["plan"].get<bool>()) {
    std::cout << fmt::format("plan      reused {} (same model and settings; --force plans again)\n",
                             plan_dir.string());
  } else {
    if (auto c = clear_stage_record(plan_dir); !c) return report(c.error());
    {
      auto read = core::read_mesh(opt.model);
      if (!read) return report(read.error());
      auto inspected = core::validate(read->mesh);
      if (!inspected) return report(inspected.error());
      const bool mending = inspected->verdict == core::Verdict::Repairable && opt.repair;
      std::cout << fmt::format(
          "inspect   {}: {}: {}\n", opt.model, core::to_string(inspected->verdict),
          mending ? inspected->problems + "; repairing it (--repair)" : inspected->reason);
      if (inspected->verdict == core::Verdict::Rejected)
        return report({core::ErrorCode::InvalidMesh, opt.model + ": " + inspected->reason});
      if (inspected->verdict == core::Verdict::Repairable && !opt.repair)
        return report({core::ErrorCode::InvalidMesh,
                       fmt::format("{}: {} (run again with --repair)", opt.model, inspected->problems)});
    }
    PlanRequest request;
    request.model = opt.model;
    request.dir = plan_dir;
    request.params = config->planner;
    request.printer = largest->profile;
    request.silicone = *silicone;
    request.resin = *resin;
    request.repair = opt.repair;
    if (opt.repair) request.repaired_model = dir / "model_repaired.stl";
    TerminalProgress progress;
    auto planned = plan_into_folder(request, progress);
    progress.finish();
    if (!planned) return report(planned.error());
    if (auto w = write_stage_record(plan_dir, plan_key.hex(),
                                    {{"model", opt.model}, {"time_s", seconds_since(t0)}});
        !w)
      return report(w.error());
    std::cout << fmt::format("plan      {} in {:.1f} s\n", plan_dir.string(), seconds_since(t0));
  }
  const double plan_s = seconds_since(t0);
  auto plan = core::read_json_file(plan_dir / "plan.json");
  if (!plan) return report(plan.error());
  const json& mold = (*plan)["mold"];
  if (!mold.value("checks", json::object()).value("pass", false))
    for (const auto& f : mold["checks"].value("failures", json::array()))
      std::cout << "  warning: mold check failed: " << f.get<std::string>() << '\n';
  auto parts = printed_parts(*plan, plan_dir);
  if (!parts) return report(parts.error());

  // Stage 2: slice each printed part for its printer.
  StageKey slice_key;
  slice_key.add("plan", plan_key.hex());
  slice_key.add("slicer", resolved["slicer"].dump());
  for (const auto& p : *printers) {
    slice_key.add("printer", p.name);
    slice_key.add("profile", core::to_json(p.profile).dump());
    slice_key.add("filament", core::to_json(p.filament).dump());
  }
  t0 = std::chrono::steady_clock::now();
  json slice_record;
  bool resliced = false;
  run_report["reused"]["slice"] = !opt.force && stage_is_current(gcode_dir, slice_key.hex());
  if (run_report["reused"]["slice"].get<bool>()) {
    slice_record = *read_stage_record(gcode_dir);
    std::cout << fmt::format("slice     reused {} (same parts and settings)\n", gcode_dir.string());
  } else {
    resliced = true;
    if (auto c = clear_stage_record(gcode_dir); !c) return report(c.error());
    std::vector<PartToPrint> sizes;
    for (const auto& p : *parts) sizes.push_back(p.size);
    std::vector<PrinterVolume> volumes;
    for (const auto& p : *printers)
      volumes.push_back({p.name, p.profile.bed_x_mm, p.profile.bed_y_mm, p.profile.max_z_mm});
    std::vector<std::vector<std::size_t>> excluded(parts->size());
    std::vector<std::string> refusals(parts->size());
    slice_record = {{"parts", json::object()}};
    for (std::size_t i = 0; i < parts->size();) {
      // Parts already sliced stay on their printer (all others barred), so that the load the
      // later parts are balanced against is the real one.
      auto barred = excluded;
      for (std::size_t j = 0; j < i; ++j)
        for (std::size_t p = 0; p < printers->size(); ++p)
          if ((*printers)[p].name != slice_record["parts"][(*parts)[j].name]["printer"])
            barred[j].push_back(p);
      auto assigned = assign_parts(sizes, volumes, barred);
      if (!assigned) {
        const std::string why = refusals[i].empty() ? "" : " (refused: " + refusals[i] + ")";
        return report({assigned.error().code, assigned.error().message + why});
      }
      const auto& part = (*parts)[i];
      const auto& printer = (*printers)[(*assigned)[i]];
      const auto t_part = std::chrono::steady_clock::now();
      auto params = config->slicer;
      if (auto c = fabrication::check_params(params, printer.profile); !c)
        return report(
            {c.error().code, fmt::format("{}: slicer: {}", opt.config.empty() ? "slice settings" : opt.config,
                                         c.error().message)});
      TerminalProgress progress;
      auto sliced = slice_files({part.mesh.string()}, printer.profile, printer.filament, params,
                                gcode_dir / (part.name + ".gcode"), &progress);
      progress.finish();
      if (!sliced && sliced.error().code == core::ErrorCode::InvalidArgument) {
        // The slicer's placement refused it there (a turn the box test allowed does not fit with
        // its skirt, say): try the part on another printer.
        excluded[i].push_back((*assigned)[i]);
        refusals[i] +=
            (refusals[i].empty() ? "" : "; ") + fmt::format("{}: {}", printer.name, sliced.error().message);
        continue;
      }
      if (!sliced) return report(sliced.error());
      // The workcell's own fit check has the last word (it reads the program as the printer will
      // get it, start G-code included): a part it would refuse goes to another printer now.
      devices::WorkcellJob job;
      job.name = part.name;
      job.needs = devices::analyze_gcode(sliced->gcode);
      if (const std::string why = devices::fit_problem(job, printer.printer); !why.empty()) {
        std::cout << fmt::format("slice     {:<10} refused by {}: {}; trying another printer\n", part.name,
                                 printer.name, why);
        excluded[i].push_back((*assigned)[i]);
        refusals[i] += (refusals[i].empty() ? "" : "; ") + fmt::format("{}: {}", printer.name, why);
        continue;
      }
      const auto& s = sliced->stats;
      slice_record["parts"][part.name] = {
          {"printer", printer.name},           {"printer_profile", printer.profile.name},
          {"filament", printer.filament.name}, {"layers", s.layer_count},
          {"gcode_lines", s.gcode_lines},      {"print_time_s", s.print_time_s},
          {"filament_mm", s.filament_mm},      {"filament_g", s.filament_g}};
      std::cout << fmt::format("slice     {:<10} → {:<8} {}, {}, print {}, {:.1f} g {} ({:.1f} s)\n",
                               part.name, printer.name, count(s.layer_count, "layer"),
                               count(s.gcode_lines, "line"), duration(s.print_time_s), s.filament_g,
                               printer.filament.name, seconds_since(t_part));
      for (const auto& w : s.warnings) std::cout << "  warning: " << part.name << ": " << w << '\n';
      ++i;
    }
    slice_record["time_s"] = seconds_since(t0);
    if (auto w = write_stage_record(gcode_dir, slice_key.hex(), slice_record); !w) return report(w.error());
  }
  const double slice_s = seconds_since(t0);

  // Stage 3: the casting sheet, and the pictures of the results page.
  StageKey sheet_key;
  sheet_key.add("slice", slice_key.hex());
  for (const auto& p : *parts)
    if (auto a = sheet_key.add_file(p.name, gcode_dir / (p.name + ".gcode")); !a) return report(a.error());
  t0 = std::chrono::steady_clock::now();
  run_report["reused"]["sheet"] = !opt.force && stage_is_current(sheet_dir, sheet_key.hex());
  if (run_report["reused"]["sheet"].get<bool>()) {
    std::cout << fmt::format("sheet     reused {}\n", sheet_dir.string());
  } else {
    if (auto c = clear_stage_record(sheet_dir); !c) return report(c.error());
    // Pot life, cure time and degassing come from plan.json's "materials".
    auto sheet = fabrication::write_casting_sheet(plan_dir, gcode_dir, sheet_dir);
    if (!sheet) return report(sheet.error());
    for (const auto& w : sheet->warnings) std::cout << "  warning: " << w << '\n';
    std::vector<fs::path> meshes;
    for (const auto& p : mold["parts"]) meshes.push_back(plan_dir / p["file"].get<std::string>());
    if (auto r = render_pictures(meshes, plan_dir / "assembly.ply", pictures_dir, 480); !r)
      return report(r.error());
    if (auto w = write_stage_record(sheet_dir, sheet_key.hex(), {{"time_s", seconds_since(t0)}}); !w)
      return report(w.error());
    std::cout << fmt::format("sheet     {} ({:.1f} s)\n", sheet->html.string(), seconds_since(t0));
  }
  const double sheet_s = seconds_since(t0);

  // Stage 4: print every part on its printer. A re-slice starts a fresh journal: the old one's
  // jobs are other programs.
  std::vector<std::pair<std::string, std::string>> jobs;
  for (const auto& p : *parts)
    jobs.emplace_back(p.name, slice_record["parts"][p.name]["printer"].get<std::string>());
  if (resliced || opt.force || opt.reprint) remove_journal(cell_dir);
  if (auto w = core::write_json_file(workcell_json(*entries, jobs), cell_dir / "workcell.json"); !w)
    return report(w.error());
  const double to_print_s = seconds_since(t_start);
  run_report["times_s"] = {
      {"plan", plan_s}, {"slice", slice_s}, {"sheet", sheet_s}, {"to_print", to_print_s}};
  run_report["parts"] = slice_record["parts"];
  if (auto w = core::write_json_file(run_report, dir / "run.json"); !w) return report(w.error());
  if (auto w = write_results_index(dir, build_index(dir, opt, *plan, slice_record, std::nullopt,
                                                    opt.no_print ? "Planned and sliced; not printed yet."
                                                                 : "Printing: the parts are being printed."));
      !w)
    return report(w.error());
  if (opt.no_print) {
    std::cout << fmt::format("times     plan {:.1f} s, slice {:.1f} s, sheet {:.1f} s, total {:.1f} s\n",
                             plan_s, slice_s, sheet_s, to_print_s);
    std::cout << fmt::format("open {} (not printed: run again without --no-print)\n",
                             (dir / "index.html").string());
    return Ok;
  }
  auto cell = devices::load_workcell(cell_dir / "workcell.json");
  if (!cell) return report(cell.error());
  std::optional<DriveOutcome> outcome;
  t0 = std::chrono::steady_clock::now();
  bool all_done = false;
  if (fs::exists(cell->journal_path, ec))
    if (auto status = devices::read_workcell_status(cell->journal_path);
        status && status->done == jobs.size()) {
      all_done = true;
      outcome = DriveOutcome{*status, false};
      std::cout << fmt::format("print     every part printed already (journal {})\n",
                               cell->journal_path.string());
    }
  if (!all_done) {
    DriveOptions drive;
    // In-process simulators write their print records here (a printer of a workcell file that
    // runs apart keeps its own).
    if (std::any_of(cell->printers.begin(), cell->printers.end(),
                    [](const auto& p) { return !p.sim_json.empty() && p.port.empty(); })) {
      drive.record_dir = next_record_dir(cell_dir);
      fs::create_directories(drive.record_dir, ec);
      if (ec)
        return report({core::ErrorCode::Io, fmt::format("{}: cannot create the folder: {}",
                                                        drive.record_dir.string(), ec.message())});
    }
    drive.plain_status_interval_s = 10;
    std::cout << fmt::format("print     {} on {} ({:.1f} s after the run started)\n",
                             count(jobs.size(), "part"), count(cell->printers.size(), "printer"), to_print_s);
    std::cout.flush();
    auto driven = drive_workcell(*cell, drive);
    if (!driven) return report(driven.error());
    outcome = std::move(*driven);
    // The journal's view, with its events (disconnects, recoveries, resends), for the results page.
    auto journal = devices::read_workcell_status(cell->journal_path, 1000);
    if (auto w = core::write_json_file(report_json(journal ? *journal : outcome->report),
                                       cell_dir / "status.json");
        !w)
      return report(w.error());
  }
  const double print_s = seconds_since(t0);
  const auto& result = outcome->report;
  run_report["times_s"]["print"] = print_s;
  run_report["printed"] = result.done;
  if (auto w = core::write_json_file(run_report, dir / "run.json"); !w) return report(w.error());

  std::string status;
  if (result.done == jobs.size())
    status = fmt::format("Done: all {} printed. Follow the casting sheet for the rest.",
                         count(jobs.size(), "part"));
  else
    status = fmt::format(
        "{} of {} printed; {} failed, {} cancelled, {} interrupted, {} waiting: run the same "
        "command again to go on.",
        result.done, jobs.size(), result.failed, result.cancelled, result.interrupted, result.queued);
  if (auto w = write_results_index(dir, build_index(dir, opt, *plan, slice_record, result, status)); !w)
    return report(w.error());

  // The summary.
  std::cout << "\nsummary\n";
  double filament_g = 0, longest_print_s = 0;
  std::map<std::string, std::string> states;
  for (const auto& j : result.jobs) states[j.name] = devices::to_string(j.state);
  for (const auto& p : *parts) {
    const auto& s = slice_record["parts"][p.name];
    filament_g += s["filament_g"].get<double>();
    longest_print_s = std::max(longest_print_s, s["print_time_s"].get<double>());
    std::cout << fmt::format("  {:<11} {:<8} {:<8} print {}, {:.1f} g {}  {}\n", p.name,
                             s["printer"].get<std::string>(), states.count(p.name) ? states[p.name] : "-",
                             duration(s["print_time_s"].get<double>()), s["filament_g"].get<double>(),
                             s["filament"].get<std::string>(), (gcode_dir / (p.name + ".gcode")).string());
  }
  const auto& q = mold["quantities"];
  std::cout << fmt::format("  filament    {:.1f} g in all; the longest print takes {}\n", filament_g,
                           duration(longest_print_s));
  std::cout << fmt::format("  silicone    {:.1f} mL ({})\n", q["silicone_total_ml"].get<double>(),
                           q["silicone_material"].get<std::string>());
  std::cout << fmt::format("  resin       {:.1f} mL = {:.1f} g ({})\n", q["resin"]["volume_ml"].get<double>(),
                           q["resin"]["mass_g"].get<double>(), q["resin_material"].get<std::string>());
  std::cout << fmt::format(
      "  times       plan {:.1f} s, slice {:.1f} s, sheet {:.1f} s, printing started after {:.1f} s, "
      "print {:.1f} s, total {:.1f} s\n",
      plan_s, slice_s, sheet_s, to_print_s, print_s, seconds_since(t_start));
  std::cout << fmt::format("open {}\n", (dir / "index.html").string());
  if (all_done) return Ok;
  if (const int code = drive_exit_code(*outcome, "`moldcell run` with the same arguments"); code != Ok)
    return code;
  if (result.cancelled > 0) {
    std::cerr << "moldcell: " << count(result.cancelled, "part")
              << " cancelled (see workcell/status.json); --reprint prints every part again\n";
    return DeviceFailure;
  }
  return Ok;
}

void add_run_command(CLI::App& root, Runner& chosen) {
  auto opt = std::make_shared<RunOptions>();
  auto* cmd = root.add_subcommand(
      "run",
      "The whole job: inspect (and repair) the model, plan its mold, slice the printed parts, write the "
      "casting "
      "sheet and print every part on the workcell; re-running reuses finished stages and resumes prints");
  cmd->add_option("model", opt->model, "Model file (STL, OBJ, OFF, PLY, optionally .gz), mm")->required();
  cmd->add_option("-o,--output", opt->output_dir, "Results folder (default: out/<model name>)");
  cmd->add_option(
      "--workcell", opt->workcell,
      "Workcell file (configs/workcell/README.md) whose printers print the parts; its jobs and "
      "journal are not used. Default: two simulated printers (Creality Ender-3, Ultimaker S5) in PLA");
  cmd->add_option("--config", opt->config,
                  "Settings JSON: {\"planner\": {...}, \"slicer\": {...}} (keys of configs/planner.json and "
                  "configs/slicer.json)");
  cmd->add_flag("--repair", opt->repair,
                "Repair the model first (holes, orientation, self-intersections, voids)");
  cmd->add_flag("--force", opt->force, "Recompute every stage and print every part again");
  cmd->add_flag("--reprint", opt->reprint,
                "Print every part again (a fresh workcell journal) without recomputing the other stages");
  cmd->add_flag("--no-print", opt->no_print,
                "Stop after the casting sheet (the workcell file is written; a later run prints)");
  cmd->add_option(
      "--silicone", opt->silicone,
      "Silicone profile JSON (configs/materials/); default: configs/materials/silicone_platinum_25a.json");
  cmd->add_option("--resin", opt->resin,
                  "Resin profile JSON (configs/materials/); default: configs/materials/epoxy_resin.json");
  cmd->callback([&chosen, opt] {
    if (opt->output_dir.empty()) opt->output_dir = (fs::path("out") / fs::path(opt->model).stem()).string();
    chosen = [opt] { return run_pipeline(*opt); };
  });
}

const CommandRegistration registration{"run", &add_run_command};

}  // namespace
}  // namespace moldcell::app
