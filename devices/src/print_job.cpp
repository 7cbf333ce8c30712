#include <moldcell/devices/print_job.hpp>

#include <cctype>
#include <fstream>
#include <sstream>

#include <fmt/format.h>

namespace moldcell::devices {

namespace {

/// Comment stripped, trimmed, pre-numbering removed.
std::string_view command_of(std::string_view line) {
  if (auto semi = line.find(';'); semi != std::string_view::npos) line = line.substr(0, semi);
  auto trim = [](std::string_view s) {
    const auto a = s.find_first_not_of(" \t\r\n");
    if (a == std::string_view::npos) return std::string_view{};
    return s.substr(a, s.find_last_not_of(" \t\r\n") - a + 1);
  };
  line = trim(line);
  if (line.size() > 1 && (line[0] == 'N' || line[0] == 'n') && std::isdigit(static_cast<unsigned char>(line[1]))) {
    std::size_t i = 1;
    while (i < line.size() && std::isdigit(static_cast<unsigned char>(line[i]))) ++i;
    line = trim(line.substr(i));
  }
  if (auto star = line.rfind('*'); star != std::string_view::npos) {
    bool digits = star + 1 < line.size();
    for (std::size_t i = star + 1; i < line.size(); ++i)
      digits = digits && std::isdigit(static_cast<unsigned char>(line[i]));
    if (digits) line = trim(line.substr(0, star));
  }
  return line;
}

}  // namespace

GcodeCommands parse_gcode_commands(std::string_view text) {
  GcodeCommands out;
  std::uint32_t line_no = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    ++line_no;
    const std::string_view cmd = command_of(text.substr(pos, end - pos));
    if (!cmd.empty()) {
      out.commands.emplace_back(cmd);
      out.source_lines.push_back(line_no);
    }
    pos = end + 1;
  }
  return out;
}

core::Result<GcodeCommands> load_gcode_commands(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return core::fail(core::ErrorCode::FileNotFound, path.string() + ": cannot open the G-code file");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) return core::fail(core::ErrorCode::Io, path.string() + ": read failed");
  GcodeCommands commands = parse_gcode_commands(buffer.str());
  for (std::size_t i = 0; i < commands.commands.size(); ++i) {
    for (char c : commands.commands[i]) {
      const auto u = static_cast<unsigned char>(c);
      if ((u < 0x20 && c != '\t') || u >= 0x7f)
        return core::fail(core::ErrorCode::Parse,
                          fmt::format("{}:{}: byte 0x{:02x} outside printable ASCII in a command; "
                                      "the firmware cannot checksum it",
                                      path.string(), commands.source_lines[i], u));
    }
  }
  return commands;
}

std::string_view to_string(SessionState state) {
  switch (state) {
    case SessionState::Disconnected: return "disconnected";
    case SessionState::Connecting: return "connecting";
    case SessionState::Operational: return "operational";
    case SessionState::Printing: return "printing";
    case SessionState::Pausing: return "pausing";
    case SessionState::Paused: return "paused";
    case SessionState::Resuming: return "resuming";
    case SessionState::Cancelling: return "cancelling";
    case SessionState::Error: return "error";
  }
  return "unknown";
}

std::string_view to_string(JobState state) {
  switch (state) {
    case JobState::Completed: return "completed";
    case JobState::Cancelled: return "cancelled";
    case JobState::Failed: return "failed";
  }
  return "unknown";
}

}  // namespace moldcell::devices
