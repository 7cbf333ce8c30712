// The print record as JSON lines.

#include <fstream>

#include <nlohmann/json.hpp>

#include <moldcell/sim/simulator.hpp>

namespace moldcell::sim {

namespace {
nlohmann::json vec(const core::Vec3& p) {
  return nlohmann::json::array({p.x, p.y, p.z});
}
}  // namespace

core::Result<void> write_record(const PrintRecord& record, const std::filesystem::path& path) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return core::fail(core::ErrorCode::Io, "cannot write the print record " + path.string());
  for (const std::string& c : record.commands) out << nlohmann::json{{"cmd", c}}.dump() << '\n';
  for (const std::string& f : record.fragments) out << nlohmann::json{{"fragment", f}}.dump() << '\n';
  for (const std::string& u : record.unreadable) out << nlohmann::json{{"unreadable", u}}.dump() << '\n';
  for (const ExtrusionMove& m : record.moves) {
    out << nlohmann::json{{"move", {m.start.x, m.start.y, m.start.z, m.end.x, m.end.y, m.end.z}},
                          {"e", m.filament_mm},
                          {"f", m.feedrate_mm_s},
                          {"z", m.layer_z_mm}}
               .dump()
        << '\n';
  }
  const SimSummary& s = record.summary;
  nlohmann::json sj{{"lines_received", s.lines_received},
                    {"commands_executed", s.commands_executed},
                    {"line_number_errors", s.line_number_errors},
                    {"checksum_errors", s.checksum_errors},
                    {"missing_checksum_errors", s.missing_checksum_errors},
                    {"duplicates_dropped", s.duplicates_dropped},
                    {"resends_sent", s.resends_sent},
                    {"oks_sent", s.oks_sent},
                    {"rx_bytes_dropped", s.rx_bytes_dropped},
                    {"unknown_commands", s.unknown_commands},
                    {"fragments_executed", s.fragments_executed},
                    {"fragments_refused", s.fragments_refused},
                    {"unreadable_lines", s.unreadable_lines},
                    {"cold_extrusions_prevented", s.cold_extrusions_prevented},
                    {"clamped_moves", s.clamped_moves},
                    {"faults_injected", s.faults_injected},
                    {"print_time_s", s.print_time_s},
                    {"motion_time_s", s.motion_time_s},
                    {"dwell_time_s", s.dwell_time_s},
                    {"homing_time_s", s.homing_time_s},
                    {"wait_time_s", s.wait_time_s},
                    {"elapsed_s", s.elapsed_s},
                    {"filament_mm", s.filament_mm},
                    {"layer_count", s.layer_count},
                    {"killed", s.killed},
                    {"disconnects", s.disconnects},
                    {"resets", s.resets}};
  if (!s.extents.empty()) sj["extents"] = {{"min", vec(s.extents.min)}, {"max", vec(s.extents.max)}};
  out << nlohmann::json{{"summary", sj}}.dump() << '\n';
  out.flush();
  if (!out) return core::fail(core::ErrorCode::Io, "writing the print record " + path.string() + " failed");
  return {};
}

}  // namespace moldcell::sim
