// Serial port enumeration (libserialport) and the known-boards table.

#include <moldcell/devices/discovery.hpp>

#include <algorithm>
#include <map>
#include <system_error>

#include <fmt/format.h>
#include <libserialport.h>
#include <nlohmann/json.hpp>

namespace moldcell::devices {
namespace {

using core::ErrorCode;
using core::fail;

std::optional<std::uint16_t> parse_hex16(const std::string& s) {
  if (s.size() != 4) return std::nullopt;
  unsigned value = 0;
  for (char c : s) {
    value <<= 4;
    if (c >= '0' && c <= '9')
      value |= static_cast<unsigned>(c - '0');
    else if (c >= 'a' && c <= 'f')
      value |= static_cast<unsigned>(c - 'a' + 10);
    else if (c >= 'A' && c <= 'F')
      value |= static_cast<unsigned>(c - 'A' + 10);
    else
      return std::nullopt;
  }
  return static_cast<std::uint16_t>(value);
}

// /dev/serial/by-id/<name> -> the tty it points at, so a port can be named by its serial number.
std::map<std::string, std::string> stable_links() {
  std::map<std::string, std::string> out;
  std::error_code ec;
  const std::filesystem::path dir = "/dev/serial/by-id";
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    const auto target = std::filesystem::canonical(entry.path(), ec);
    if (!ec) out[target.string()] = entry.path().string();
  }
  return out;
}

}  // namespace

std::string format_vid_pid(std::uint16_t vid, std::uint16_t pid) {
  return fmt::format("{:04x}:{:04x}", vid, pid);
}

std::string_view to_string(PortTransport t) {
  switch (t) {
    case PortTransport::Native:
      return "native";
    case PortTransport::Usb:
      return "usb";
    case PortTransport::Bluetooth:
      return "bluetooth";
  }
  return "native";
}

void describe(BoardEntry& e, core::FieldVisitor& v) {
  v.field("vid", e.vid);
  v.field("pid", e.pid);
  v.field("board", e.board);
  v.field("printers", e.printers);
  v.choice("link", e.link, {"native", "bridge", "bootloader"});
  v.field("notes", e.notes);
}

core::Result<BoardTable> BoardTable::load(const std::filesystem::path& path) {
  auto j = core::read_json_file(path);
  if (!j) return tl::unexpected(j.error());
  return parse(j->dump(), path.string());
}

core::Result<BoardTable> BoardTable::parse(std::string_view json_text, const std::string& context) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(json_text, nullptr, true, /*ignore_comments=*/true);
  } catch (const nlohmann::json::parse_error& e) {
    return fail(ErrorCode::Config, fmt::format("{}: not valid JSON ({})", context, e.what()));
  }
  if (!j.is_object() || !j.contains("boards") || !j["boards"].is_array() || j.size() != 1)
    return fail(ErrorCode::Config, context + ": expected an object with one key, \"boards\": [ ... ]");

  BoardTable table;
  std::vector<std::string> problems;
  std::map<std::pair<std::uint16_t, int>, std::size_t> seen;
  for (std::size_t i = 0; i < j["boards"].size(); ++i) {
    const std::string where = fmt::format("{}: boards[{}]", context, i);
    BoardEntry e;
    auto applied = core::apply_json(
        j["boards"][i], [&](core::FieldVisitor& v) { describe(e, v); }, where);
    if (!applied) {
      problems.push_back(applied.error().message);
      continue;
    }
    const auto vid = parse_hex16(e.vid);
    const auto pid = e.pid == "*" ? std::optional<std::uint16_t>(0) : parse_hex16(e.pid);
    if (!vid) problems.push_back(fmt::format("{}: \"vid\" = \"{}\" is not four hex digits", where, e.vid));
    if (!pid)
      problems.push_back(fmt::format("{}: \"pid\" = \"{}\" is not four hex digits or \"*\"", where, e.pid));
    if (e.board.empty()) problems.push_back(where + ": \"board\" is required");
    if (!vid || !pid) continue;
    const Key key{*vid, e.pid == "*" ? -1 : static_cast<int>(*pid)};
    const auto [it, inserted] = seen.emplace(std::make_pair(key.vid, key.pid), i);
    if (!inserted)
      problems.push_back(fmt::format("{}: {}:{} repeats boards[{}]", where, e.vid, e.pid, it->second));
    table.entries_.push_back(std::move(e));
    table.keys_.push_back(key);
  }
  if (!problems.empty()) return fail(ErrorCode::Config, fmt::format("{}", fmt::join(problems, "; ")));
  return table;
}

const BoardEntry* BoardTable::match(std::uint16_t vid, std::uint16_t pid) const {
  const BoardEntry* vendor_wide = nullptr;
  for (std::size_t i = 0; i < keys_.size(); ++i) {
    if (keys_[i].vid != vid) continue;
    if (keys_[i].pid == pid) return &entries_[i];
    if (keys_[i].pid == -1) vendor_wide = &entries_[i];
  }
  return vendor_wide;
}

core::Result<std::vector<SerialPortInfo>> list_serial_ports() {
  sp_port** list = nullptr;
  const sp_return rc = sp_list_ports(&list);
  if (rc != SP_OK) {
    char* msg = sp_last_error_message();
    std::string text = msg ? msg : "unknown error";
    sp_free_error_message(msg);
    return fail(ErrorCode::Device, "cannot list serial ports: " + text);
  }
  const auto links = stable_links();
  std::vector<SerialPortInfo> out;
  for (sp_port** p = list; *p; ++p) {
    SerialPortInfo info;
    info.path = sp_get_port_name(*p);
    if (const char* d = sp_get_port_description(*p)) info.description = d;
    std::error_code ec;
    const auto canonical = std::filesystem::canonical(info.path, ec);
    if (auto it = links.find(ec ? info.path : canonical.string()); it != links.end())
      info.stable_path = it->second;
    switch (sp_get_port_transport(*p)) {
      case SP_TRANSPORT_USB: {
        info.transport = PortTransport::Usb;
        UsbIdentity usb;
        int vid = 0, pid = 0, bus = -1, address = -1;
        if (sp_get_port_usb_vid_pid(*p, &vid, &pid) == SP_OK) {
          usb.vid = static_cast<std::uint16_t>(vid);
          usb.pid = static_cast<std::uint16_t>(pid);
        }
        if (sp_get_port_usb_bus_address(*p, &bus, &address) == SP_OK) {
          usb.bus = bus;
          usb.address = address;
        }
        // libserialport owns these strings (they live as long as the port struct).
        if (const char* s = sp_get_port_usb_manufacturer(*p)) usb.manufacturer = s;
        if (const char* s = sp_get_port_usb_product(*p)) usb.product = s;
        if (const char* s = sp_get_port_usb_serial(*p)) usb.serial_number = s;
        info.usb = std::move(usb);
        break;
      }
      case SP_TRANSPORT_BLUETOOTH:
        info.transport = PortTransport::Bluetooth;
        break;
      case SP_TRANSPORT_NATIVE:
        info.transport = PortTransport::Native;
        break;
    }
    out.push_back(std::move(info));
  }
  sp_free_port_list(list);
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.path < b.path; });
  return out;
}

std::vector<DiscoveredPort> match_boards(const std::vector<SerialPortInfo>& ports, const BoardTable& table) {
  std::vector<DiscoveredPort> out;
  for (const auto& port : ports) {
    DiscoveredPort d{port, std::nullopt};
    if (port.usb)
      if (const auto* e = table.match(port.usb->vid, port.usb->pid)) d.board = *e;
    out.push_back(std::move(d));
  }
  return out;
}

}  // namespace moldcell::devices
