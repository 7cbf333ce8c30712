// Workcell file, G-code requirements, fitting and the job queue.

#include <moldcell/devices/workcell.hpp>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/core/atomic_file.hpp>

#include "machine_tracker.hpp"

namespace moldcell::devices {
namespace {

using core::ErrorCode;
using core::fail;

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

std::optional<double> to_number(std::string_view s) {
  s = trim(s);
  double v = 0;
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p == s.data() || !std::isfinite(v)) return std::nullopt;
  return v;
}

// Header comments: "; key = value" (PrusaSlicer, Orca, Slic3r) and ";KEY:value" (Cura).
void read_header_comment(std::string_view comment, JobRequirements& r) {
  comment = trim(comment);
  std::string_view key, value;
  if (const auto eq = comment.find('='); eq != std::string_view::npos) {
    key = trim(comment.substr(0, eq));
    value = trim(comment.substr(eq + 1));
  } else if (const auto colon = comment.find(':'); colon != std::string_view::npos) {
    key = trim(comment.substr(0, colon));
    value = trim(comment.substr(colon + 1));
  } else {
    return;
  }
  const std::string k = lower(std::string(key));
  // Multi-extruder files list one value per tool ("0.4,0.4"): the first tool is the one we drive.
  const std::string_view first = value.substr(0, std::min(value.find(','), value.find(';')));
  if (k == "filament_type" || k == "material" || k == "extruder_train.0.material.type") {
    if (r.material.empty() && !trim(first).empty()) r.material = std::string(trim(first));
  } else if (k == "nozzle_diameter" || k == "extruder_train.0.nozzle.diameter") {
    if (auto v = to_number(first); v && r.nozzle_diameter_mm == 0) r.nozzle_diameter_mm = *v;
  } else if (k == "filament_diameter") {
    if (auto v = to_number(first); v && r.filament_diameter_mm == 0) r.filament_diameter_mm = *v;
  }
}

}  // namespace

JobRequirements analyze_gcode(std::string_view text) {
  JobRequirements r;
  MachineTracker m;
  std::size_t start = 0;
  while (start < text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(start, end - start);
    start = end + 1;
    std::string_view code = line;
    if (const auto semi = line.find(';'); semi != std::string_view::npos) {
      read_header_comment(line.substr(semi + 1), r);
      code = line.substr(0, semi);
    }
    code = trim(code);
    if (code.empty()) continue;
    // Skip a leading line number of pre-numbered files.
    if (code[0] == 'N' || code[0] == 'n') {
      const auto sp = code.find(' ');
      if (sp == std::string_view::npos) continue;
      code = trim(code.substr(sp));
    }
    const double before[4] = {m.machine(MachineTracker::X), m.machine(MachineTracker::Y),
                              m.machine(MachineTracker::Z), m.machine(MachineTracker::E)};
    if (!m.apply(code)) continue;
    const core::Vec3 from{before[0], before[1], before[2]};
    const core::Vec3 to{m.machine(MachineTracker::X), m.machine(MachineTracker::Y),
                        m.machine(MachineTracker::Z)};
    r.motion_extents.extend(to);
    const bool moved = from.x != to.x || from.y != to.y || from.z != to.z;
    if (moved && m.machine(MachineTracker::E) > before[3] + 1e-9) {
      r.part_extents.extend(from);
      r.part_extents.extend(to);
    }
  }
  return r;
}

std::string command_digest(const GcodeCommands& program) {
  std::uint64_t h = 1469598103934665603ull;
  auto mix = [&](unsigned char c) {
    h ^= c;
    h *= 1099511628211ull;
  };
  for (const auto& c : program.commands) {
    for (unsigned char ch : c) mix(ch);
    mix('\n');
  }
  return fmt::format("{:016x}:{}", h, program.commands.size());
}

namespace {

struct PrinterEntry {
  std::string name, port, profile, material;
  bool continuous = false;
  double temperature_interval_s = 2;
};
void describe(PrinterEntry& p, core::FieldVisitor& v) {
  v.field("name", p.name);
  v.field("port", p.port);
  v.field("profile", p.profile);
  v.field("material", p.material);
  v.field("continuous", p.continuous);
  v.field("temperature_interval_s", p.temperature_interval_s, {0, 60});
  if (auto c = core::check_port(p.port); !p.port.empty() && !c)
    v.check(false, "port", "= " + c.error().message);
}

struct JobEntry {
  std::string name, gcode, material, printer;
  int copies = 1;
  double nozzle_diameter_mm = 0;
  double filament_diameter_mm = 0;
};
void describe(JobEntry& j, core::FieldVisitor& v) {
  v.field("name", j.name);
  v.field("gcode", j.gcode);
  v.field("copies", j.copies, {1, 1000});
  v.field("material", j.material);
  v.field("nozzle_diameter_mm", j.nozzle_diameter_mm, {0, 1.5});
  v.field("filament_diameter_mm", j.filament_diameter_mm, {0, 3.5});
  v.field("printer", j.printer);
}

std::filesystem::path resolve(const std::filesystem::path& base, const std::string& p) {
  const std::filesystem::path path(p);
  return path.is_absolute() ? path : (base / path).lexically_normal();
}

core::Result<std::string> read_text(const std::filesystem::path& path) {
  if (auto c = core::check_input_file(path); !c) return tl::unexpected(c.error());
  std::ifstream in(path, std::ios::binary);
  if (!in) return fail(ErrorCode::FileNotFound, path.string() + ": cannot open the G-code file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return fail(ErrorCode::Io, path.string() + ": read failed");
  return ss.str();
}

}  // namespace

core::Result<WorkcellFileInfo> read_workcell_file_info(const std::filesystem::path& path) {
  auto j = core::read_json_file(path);
  if (!j) return tl::unexpected(j.error());
  if (!j->is_object())
    return fail(ErrorCode::Config, path.string() + ": the workcell file must be a JSON object");
  const auto base = path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path();
  WorkcellFileInfo info;
  info.journal_path = j->contains("journal") && (*j)["journal"].is_string()
                          ? resolve(base, (*j)["journal"].get<std::string>())
                          : std::filesystem::path(path.string() + ".journal.sqlite");
  if (j->contains("printers") && (*j)["printers"].is_array())
    for (const auto& e : (*j)["printers"])
      if (e.is_object() && e.contains("name") && e["name"].is_string())
        info.printers.emplace_back(e["name"].get<std::string>(), e.contains("port") && e["port"].is_string()
                                                                     ? e["port"].get<std::string>()
                                                                     : "");
  return info;
}

core::Result<Workcell> load_workcell(const std::filesystem::path& path) {
  auto j = core::read_json_file(path);
  if (!j) return tl::unexpected(j.error());
  const std::string ctx = path.string();
  if (!j->is_object()) return fail(ErrorCode::Config, ctx + ": the workcell file must be a JSON object");
  std::vector<std::string> problems;
  for (const auto& [k, _] : j->items())
    if (k != "name" && k != "journal" && k != "printers" && k != "jobs")
      problems.push_back("unknown key " + k);
  Workcell cell;
  cell.file = path;
  const auto base = path.parent_path().empty() ? std::filesystem::path(".") : path.parent_path();
  cell.name = path.stem().string();
  if (j->contains("name") && !(*j)["name"].is_string())
    problems.push_back(fmt::format("\"name\" must be a string, not {} {}",
                                   (*j)["name"].is_array() || (*j)["name"].is_object() ? "an" : "a",
                                   (*j)["name"].type_name()));
  else if (j->contains("name"))
    cell.name = (*j)["name"].get<std::string>();
  if (j->contains("journal") && !(*j)["journal"].is_string())
    problems.push_back("\"journal\" must be a string");
  cell.journal_path = j->contains("journal") && (*j)["journal"].is_string()
                          ? resolve(base, (*j)["journal"].get<std::string>())
                          : std::filesystem::path(path.string() + ".journal.sqlite");
  // Checked before any printer is touched, as `workcell status` refuses a journal it cannot read;
  // a missing folder is created by Journal::open, so it only has to be creatable.
  {
    std::error_code ec;
    const auto& journal = cell.journal_path;
    auto c = std::filesystem::exists(journal, ec) || journal.parent_path().empty()
                 ? core::check_output_path(journal)
                 : core::check_output_folder(journal.parent_path());
    if (!c) problems.push_back("\"journal\": " + c.error().message);
  }
  if (!j->contains("printers") || !(*j)["printers"].is_array() || (*j)["printers"].empty())
    problems.push_back("\"printers\" must be a non-empty array");
  if (!j->contains("jobs") || !(*j)["jobs"].is_array()) problems.push_back("\"jobs\" must be an array");
  if (!problems.empty())
    return fail(ErrorCode::Config, fmt::format("{}: {}", ctx, fmt::join(problems, "; ")));

  std::set<std::string> printer_names;
  for (std::size_t i = 0; i < (*j)["printers"].size(); ++i) {
    nlohmann::json entry = (*j)["printers"][i];
    const std::string where = fmt::format("{}: printers[{}]", ctx, i);
    WorkcellPrinter p;
    if (entry.is_object() && entry.contains("sim")) {
      if (!entry["sim"].is_object()) {
        problems.push_back(where + ": \"sim\" must be an object");
        continue;
      }
      p.sim_json = entry["sim"].dump();
      entry.erase("sim");
    }
    PrinterEntry e;
    if (auto r = core::apply_json(
            entry, [&](core::FieldVisitor& v) { describe(e, v); }, where);
        !r) {
      problems.push_back(r.error().message);
      continue;
    }
    if (e.name.empty()) problems.push_back(where + ": \"name\" is required");
    if (!printer_names.insert(e.name).second)
      problems.push_back(where + ": printer name " + e.name + " repeats");
    if (e.port.empty() && p.sim_json.empty())
      problems.push_back(where +
                         ": give \"port\" (a real printer), \"sim\" (a simulated one) or both (a "
                         "simulator started apart, reachable at port)");
    p.name = e.name;
    p.port = e.port;
    p.material = e.material;
    p.continuous = e.continuous;
    p.temperature_interval_s = e.temperature_interval_s;
    if (!e.profile.empty()) {
      p.profile_path = resolve(base, e.profile);
      auto prof = core::load_printer_profile(p.profile_path);
      if (!prof) {
        problems.push_back(prof.error().message);
        continue;
      }
      p.profile = *prof;
    }
    if (p.material.size() > 5 && p.material.substr(p.material.size() - 5) == ".json") {
      auto mat = core::load_material_profile(resolve(base, p.material));
      if (!mat) {
        problems.push_back(mat.error().message);
        continue;
      }
      if (const auto* f = std::get_if<core::FilamentProfile>(&*mat))
        p.material = f->name;
      else
        problems.push_back(where + ": \"material\" " + e.material + " is a casting material, not a filament");
    }
    cell.printers.push_back(std::move(p));
  }

  std::set<std::string> job_names;
  std::map<std::string, std::pair<std::string, GcodeCommands>> loaded;  // path -> text, commands
  for (std::size_t i = 0; i < (*j)["jobs"].size(); ++i) {
    const std::string where = fmt::format("{}: jobs[{}]", ctx, i);
    JobEntry e;
    if (auto r = core::apply_json((*j)["jobs"][i], [&](core::FieldVisitor& v) { describe(e, v); }, where);
        !r) {
      problems.push_back(r.error().message);
      continue;
    }
    if (e.gcode.empty()) {
      problems.push_back(where + ": \"gcode\" is required");
      continue;
    }
    const auto gcode = resolve(base, e.gcode);
    if (e.name.empty()) e.name = gcode.stem().string();
    if (!e.printer.empty() && !printer_names.count(e.printer))
      problems.push_back(where + ": \"printer\" " + e.printer + " is not a printer of this workcell");
    auto it = loaded.find(gcode.string());
    if (it == loaded.end()) {
      auto text = read_text(gcode);
      if (!text) {
        problems.push_back(text.error().message);
        continue;
      }
      auto commands = load_gcode_commands(gcode);
      if (!commands) {
        problems.push_back(commands.error().message);
        continue;
      }
      it = loaded.emplace(gcode.string(), std::make_pair(std::move(*text), std::move(*commands))).first;
    }
    WorkcellJob job;
    job.gcode = gcode;
    job.needs = analyze_gcode(it->second.first);
    if (!e.material.empty()) job.needs.material = e.material;
    if (e.nozzle_diameter_mm > 0) job.needs.nozzle_diameter_mm = e.nozzle_diameter_mm;
    if (e.filament_diameter_mm > 0) job.needs.filament_diameter_mm = e.filament_diameter_mm;
    job.printer = e.printer;
    job.program = it->second.second;
    job.digest = command_digest(job.program);
    for (int c = 0; c < e.copies; ++c) {
      WorkcellJob copy = job;
      copy.name = c == 0 ? e.name : fmt::format("{}#{}", e.name, c + 1);
      if (!job_names.insert(copy.name).second)
        problems.push_back(where + ": job name " + copy.name + " repeats");
      cell.jobs.push_back(std::move(copy));
    }
  }
  if (!problems.empty()) return fail(ErrorCode::Config, fmt::format("{}", fmt::join(problems, "; ")));
  return cell;
}

std::string fit_problem(const WorkcellJob& job, const WorkcellPrinter& printer) {
  const auto& n = job.needs;
  const auto& p = printer.profile;
  std::vector<std::string> why;
  if (!job.printer.empty() && job.printer != printer.name)
    why.push_back("the job is pinned to " + job.printer);
  // The head may go as far beyond the bed as the profile's travel margin (the MK3S purges its
  // nozzle at Y −3), as the preflight check allows.
  constexpr double tol = 0.5;
  const double xy_tol = tol + std::max(0.0, p.travel_margin_mm);
  if (!n.part_extents.empty()) {
    const auto& b = n.part_extents;
    if (b.min.x < -xy_tol || b.min.y < -xy_tol || b.max.x > p.bed_x_mm + xy_tol ||
        b.max.y > p.bed_y_mm + xy_tol)
      why.push_back(
          fmt::format("the part spans X {:.1f}..{:.1f} Y {:.1f}..{:.1f} mm, the bed is {:.0f} x {:.0f} mm",
                      b.min.x, b.max.x, b.min.y, b.max.y, p.bed_x_mm, p.bed_y_mm));
    if (b.max.z > p.max_z_mm + tol)
      why.push_back(
          fmt::format("the part is {:.1f} mm tall, the printer reaches {:.0f} mm", b.max.z, p.max_z_mm));
  }
  if (n.nozzle_diameter_mm > 0 && std::abs(n.nozzle_diameter_mm - p.nozzle_diameter_mm) > 0.01)
    why.push_back(fmt::format("the job needs a {:.2f} mm nozzle, the printer has {:.2f} mm",
                              n.nozzle_diameter_mm, p.nozzle_diameter_mm));
  if (n.filament_diameter_mm > 0 && std::abs(n.filament_diameter_mm - p.filament_diameter_mm) > 0.05)
    why.push_back(fmt::format("the job needs {:.2f} mm filament, the printer takes {:.2f} mm",
                              n.filament_diameter_mm, p.filament_diameter_mm));
  if (!n.material.empty() && lower(n.material) != lower(printer.material))
    why.push_back(fmt::format("the job needs {}, the printer has {} loaded", n.material,
                              printer.material.empty() ? "no declared material" : printer.material));
  return fmt::format("{}", fmt::join(why, "; "));
}

FitPlan plan_fits(const Workcell& cell) {
  FitPlan plan;
  plan.candidates.resize(cell.printers.size());
  for (std::size_t j = 0; j < cell.jobs.size(); ++j) {
    std::vector<std::string> reasons;
    for (std::size_t p = 0; p < cell.printers.size(); ++p) {
      auto why = fit_problem(cell.jobs[j], cell.printers[p]);
      if (why.empty())
        plan.candidates[p].push_back(j);
      else
        reasons.push_back(cell.printers[p].name + ": " + why);
    }
    if (reasons.size() == cell.printers.size())
      plan.unfit.emplace_back(
          j, fmt::format("no printer fits job {} ({})", cell.jobs[j].name, fmt::join(reasons, "; ")));
  }
  return plan;
}

JobQueue::JobQueue(const Workcell& cell, std::vector<std::size_t> queued_jobs)
    : cell_(cell), fits_(plan_fits(cell)), queue_(std::move(queued_jobs)) {}

std::optional<std::size_t> JobQueue::take(std::size_t printer) {
  MOLDCELL_ASSERT(printer < cell_.printers.size());
  std::lock_guard lock(mutex_);
  const auto& mine = fits_.candidates[printer];
  for (auto it = queue_.begin(); it != queue_.end(); ++it) {
    if (std::binary_search(mine.begin(), mine.end(), *it)) {
      const std::size_t job = *it;
      queue_.erase(it);
      return job;
    }
  }
  return std::nullopt;
}

void JobQueue::give_back(std::size_t job) {
  std::lock_guard lock(mutex_);
  queue_.insert(std::lower_bound(queue_.begin(), queue_.end(), job), job);
}

std::vector<std::size_t> JobQueue::remaining() const {
  std::lock_guard lock(mutex_);
  return queue_;
}

void describe(WorkcellRunParams& p, core::FieldVisitor& v) {
  v.choice("on_interrupted", p.on_interrupted, {"resume", "cancel"});
  v.field("reserve_ahead", p.reserve_ahead, {64, 100000});
  v.field("probe_timeout_s", p.probe_timeout_s, {0.5, 60});
  v.field("handshake_timeout_s", p.handshake_timeout_s, {1, 120});
  v.field("dtr", p.dtr);
  v.field("reconnect_timeout_s", p.reconnect_timeout_s, {0, 3600});
  v.field("cancel_poll_s", p.cancel_poll_s, {0.05, 10});
  v.object("journal", [&](core::FieldVisitor& sub) { describe(p.journal, sub); });
}

}  // namespace moldcell::devices
