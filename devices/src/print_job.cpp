#include <moldcell/devices/print_job.hpp>

#include <cctype>
#include <fstream>
#include <sstream>

#include <fmt/format.h>

namespace moldcell::devices {

namespace {

/// `( ... )` comments removed (Marlin 1.1 has no PAREN_COMMENTS: it would parse their words).
std::string strip_paren_comments(std::string_view line) {
  std::string out;
  out.reserve(line.size());
  int depth = 0;
  for (char c : line) {
    if (c == '(')
      ++depth;
    else if (c == ')' && depth > 0)
      --depth;
    else if (depth == 0)
      out += c;
  }
  return out;
}

/// The plain ASCII form of one code point (diacritics dropped); '?' when there is none.
std::string ascii_of(std::uint32_t cp) {
  struct Map {
    std::uint32_t from, to;
    const char* text;
  };
  static const Map table[] = {
      {0xC0, 0xC5, "A"},     {0xC6, 0xC6, "AE"},     {0xC7, 0xC7, "C"},       {0xC8, 0xCB, "E"},
      {0xCC, 0xCF, "I"},     {0xD0, 0xD0, "D"},      {0xD1, 0xD1, "N"},       {0xD2, 0xD6, "O"},
      {0xD7, 0xD7, "x"},     {0xD8, 0xD8, "O"},      {0xD9, 0xDC, "U"},       {0xDD, 0xDD, "Y"},
      {0xDF, 0xDF, "ss"},    {0xE0, 0xE5, "a"},      {0xE6, 0xE6, "ae"},      {0xE7, 0xE7, "c"},
      {0xE8, 0xEB, "e"},     {0xEC, 0xEF, "i"},      {0xF1, 0xF1, "n"},       {0xF2, 0xF6, "o"},
      {0xF8, 0xF8, "o"},     {0xF9, 0xFC, "u"},      {0xFD, 0xFD, "y"},       {0xFF, 0xFF, "y"},
      {0xB0, 0xB0, "deg"},   {0x152, 0x152, "OE"},   {0x153, 0x153, "oe"},    {0x2013, 0x2014, "-"},
      {0x2018, 0x2019, "'"}, {0x201C, 0x201D, "\""}, {0x2026, 0x2026, "..."}, {0xA0, 0xA0, " "}};
  for (const Map& m : table)
    if (cp >= m.from && cp <= m.to) return m.text;
  return "?";
}

/// UTF-8 (or, for bytes that are not UTF-8, Latin-1) text as printable ASCII.
std::string transliterate(std::string_view text) {
  std::string out;
  for (std::size_t i = 0; i < text.size();) {
    const auto u = static_cast<unsigned char>(text[i]);
    if (u < 0x80) {
      out += (u < 0x20 && u != '\t') || u == 0x7f ? '?' : static_cast<char>(u);
      ++i;
      continue;
    }
    int len = (u & 0xE0) == 0xC0 ? 2 : (u & 0xF0) == 0xE0 ? 3 : (u & 0xF8) == 0xF0 ? 4 : 0;
    std::uint32_t cp = len == 2 ? (u & 0x1F) : len == 3 ? (u & 0x0F) : (u & 0x07);
    bool ok = len > 0 && i + static_cast<std::size_t>(len) <= text.size();
    for (int k = 1; ok && k < len; ++k) {
      const auto c = static_cast<unsigned char>(text[i + static_cast<std::size_t>(k)]);
      ok = (c & 0xC0) == 0x80;
      cp = (cp << 6) | (c & 0x3F);
    }
    if (!ok) {
      cp = u;  // Latin-1
      len = 1;
    }
    out += ascii_of(cp);
    i += static_cast<std::size_t>(len);
  }
  return out;
}

bool is_message_command(std::string_view cmd) {
  if (cmd.size() < 4 || (cmd[0] != 'M' && cmd[0] != 'm')) return false;
  const std::string_view word =
      cmd.substr(1, cmd.find_first_of(" \t") == std::string_view::npos ? std::string_view::npos
                                                                       : cmd.find_first_of(" \t") - 1);
  return word == "117" || word == "118";
}

/// Comment stripped, trimmed, pre-numbering removed.
std::string_view command_of(std::string_view line) {
  if (auto semi = line.find(';'); semi != std::string_view::npos) line = line.substr(0, semi);
  auto trim = [](std::string_view s) {
    const auto a = s.find_first_not_of(" \t\r\n");
    if (a == std::string_view::npos) return std::string_view{};
    return s.substr(a, s.find_last_not_of(" \t\r\n") - a + 1);
  };
  line = trim(line);
  if (line.size() > 1 && (line[0] == 'N' || line[0] == 'n') &&
      std::isdigit(static_cast<unsigned char>(line[1]))) {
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
  if (text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);  // a UTF-8 byte order mark
  std::uint32_t line_no = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    ++line_no;
    std::string_view raw = text.substr(pos, end - pos);
    pos = end + 1;
    std::string unparenthesised;
    if (raw.find('(') != std::string_view::npos && !is_message_command(command_of(raw))) {
      unparenthesised = strip_paren_comments(raw.substr(0, raw.find(';')));
      raw = unparenthesised;
    }
    const std::string_view cmd = command_of(raw);
    if (cmd.empty()) continue;
    std::string command(cmd);
    if (is_message_command(command)) {
      // Display text: a firmware shows ASCII only, and non-ASCII bytes have no checksum it
      // agrees on, so it is transliterated.
      command = transliterate(command);
    }
    out.commands.push_back(std::move(command));
    out.source_lines.push_back(line_no);
  }
  return out;
}

core::Result<GcodeCommands> load_gcode_commands(const std::filesystem::path& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec))
    return core::fail(core::ErrorCode::InvalidArgument, path.string() + ": is a folder, not a G-code file");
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
    case SessionState::Disconnected:
      return "disconnected";
    case SessionState::Connecting:
      return "connecting";
    case SessionState::Operational:
      return "operational";
    case SessionState::Printing:
      return "printing";
    case SessionState::Pausing:
      return "pausing";
    case SessionState::Paused:
      return "paused";
    case SessionState::Resuming:
      return "resuming";
    case SessionState::Cancelling:
      return "cancelling";
    case SessionState::Error:
      return "error";
  }
  return "unknown";
}

std::string_view to_string(JobState state) {
  switch (state) {
    case JobState::Completed:
      return "completed";
    case JobState::Cancelled:
      return "cancelled";
    case JobState::Failed:
      return "failed";
  }
  return "unknown";
}

}  // namespace moldcell::devices
