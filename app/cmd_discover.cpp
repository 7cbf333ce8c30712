// moldcell discover: serial ports with their USB identity, matched against configs/boards.json,
// and (--watch) USB arrivals and removals while it runs.

#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/devices/discovery.hpp>

#include "common.hpp"

namespace moldcell::app {
namespace {

struct DiscoverOptions {
  std::string boards;
  bool watch = false;
  bool json = false;
};

// configs/boards.json: --boards, $MOLDCELL_CONFIGS, or next to the executable (installed tree
// share/moldcell/configs, or a build directory inside the source tree).
std::filesystem::path find_boards(const std::string& given) {
  if (!given.empty()) return given;
  if (const char* env = std::getenv("MOLDCELL_CONFIGS")) return std::filesystem::path(env) / "boards.json";
  std::error_code ec;
  const auto exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec)
    for (auto dir = exe.parent_path(); !dir.empty() && dir != dir.root_path(); dir = dir.parent_path()) {
      for (const auto& candidate :
           {dir / "configs" / "boards.json", dir / "share" / "moldcell" / "configs" / "boards.json"})
        if (std::filesystem::exists(candidate)) return candidate;
    }
  return "configs/boards.json";
}

std::string or_dash(const std::string& s) {
  return s.empty() ? "-" : s;
}

nlohmann::json to_json(const devices::DiscoveredPort& d) {
  nlohmann::json j{{"path", d.port.path},
                   {"stable_path", d.port.stable_path},
                   {"description", d.port.description},
                   {"transport", devices::to_string(d.port.transport)}};
  if (d.port.usb) {
    const auto& u = *d.port.usb;
    j["usb"] = {{"vid_pid", devices::format_vid_pid(u.vid, u.pid)},
                {"manufacturer", u.manufacturer},
                {"product", u.product},
                {"serial_number", u.serial_number},
                {"bus", u.bus},
                {"address", u.address}};
  }
  if (d.board)
    j["board"] = {{"board", d.board->board},
                  {"printers", d.board->printers},
                  {"link", d.board->link},
                  {"notes", d.board->notes}};
  return j;
}

void print_event(const devices::UsbEvent& e, const devices::BoardTable& table) {
  const auto& d = e.device;
  const auto* board = table.match(d.vid, d.pid);
  std::cout << fmt::format("{} {} bus {} address {}  {} {}  {}{}\n",
                           e.kind == devices::UsbEvent::Kind::Arrived ? "arrived" : "removed",
                           devices::format_vid_pid(d.vid, d.pid), d.bus, d.address, or_dash(d.manufacturer),
                           or_dash(d.product), board ? board->board : "unknown device",
                           board ? " (" + board->printers + ")" : "")
            << std::flush;
}

int run_discover(const DiscoverOptions& opts) {
  const auto boards = find_boards(opts.boards);
  auto table = devices::BoardTable::load(boards);
  if (!table) return report(table.error());
  if (verbose()) std::cerr << "moldcell: boards from " << boards.string() << '\n';
  auto ports = devices::list_serial_ports();
  if (!ports) return report(ports.error());
  const auto found = devices::match_boards(*ports, *table);
  auto usb = devices::list_usb_devices();

  if (opts.json) {
    nlohmann::json out{{"ports", nlohmann::json::array()}, {"usb_devices", nlohmann::json::array()}};
    for (const auto& d : found) out["ports"].push_back(to_json(d));
    if (usb)
      for (const auto& u : *usb) {
        const auto* b = table->match(u.vid, u.pid);
        out["usb_devices"].push_back({{"vid_pid", devices::format_vid_pid(u.vid, u.pid)},
                                      {"manufacturer", u.manufacturer},
                                      {"product", u.product},
                                      {"serial_number", u.serial_number},
                                      {"board", b ? b->board : ""}});
      }
    else
      out["usb_error"] = usb.error().message;
    std::cout << out.dump(2) << '\n';
  } else {
    std::size_t usb_ports = 0;
    for (const auto& d : found) {
      std::cout << d.port.path;
      if (!d.port.stable_path.empty()) std::cout << "  (" << d.port.stable_path << ")";
      std::cout << '\n';
      if (d.port.usb) {
        ++usb_ports;
        const auto& u = *d.port.usb;
        std::cout << fmt::format("  usb {}  manufacturer {}  product {}  serial {}\n",
                                 devices::format_vid_pid(u.vid, u.pid), or_dash(u.manufacturer),
                                 or_dash(u.product), or_dash(u.serial_number));
        if (d.board)
          std::cout << fmt::format("  board {} — usually {}{}\n", d.board->board, d.board->printers,
                                   d.board->notes.empty() ? "" : "\n  note: " + d.board->notes);
        else
          std::cout << "  board not in the table (add it to configs/boards.json)\n";
      } else {
        std::cout << fmt::format("  {} port{}\n", devices::to_string(d.port.transport),
                                 d.port.description.empty() ? "" : ": " + d.port.description);
      }
    }
    // Known boards without a serial port: bootloaders, vendor-protocol printers.
    if (usb)
      for (const auto& u : *usb) {
        const auto* b = table->match(u.vid, u.pid);
        if (!b) continue;
        bool has_port = false;
        for (const auto& d : found)
          if (d.port.usb && d.port.usb->bus == u.bus && d.port.usb->address == u.address) has_port = true;
        if (!has_port)
          std::cout << fmt::format("usb {} bus {} address {} (no serial port): {} — {}\n",
                                   devices::format_vid_pid(u.vid, u.pid), u.bus, u.address, b->board,
                                   b->printers);
      }
    if (usb_ports == 0) {
      if (!usb)
        std::cout << "No USB devices: USB is not accessible on this machine (" << usb.error().message
                  << ").\n";
      else if (usb->empty())
        std::cout << "No USB devices are attached.\n";
      else
        std::cout << fmt::format(
            "No USB serial ports ({} USB device{} attached, none of them a serial port).\n", usb->size(),
            usb->size() == 1 ? "" : "s");
    }
  }
  if (!opts.watch) return Ok;

  std::mutex out_mutex;
  const devices::BoardTable& board_table = *table;
  auto watcher = devices::UsbHotplugWatcher::start(
      [&](const devices::UsbEvent& e) {
        std::lock_guard lock(out_mutex);
        print_event(e, board_table);
      },
      devices::HotplugParams{.report_present = false});
  if (!watcher) return report(watcher.error());
  std::cerr << "watching USB arrivals and removals; Ctrl-C stops\n";
  TerminalProgress interrupt;  // only for its SIGINT flag
  while (!interrupt.cancelled()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  return Interrupted;
}

void add_discover_command(CLI::App& root, Runner& chosen) {
  auto opts = std::make_shared<DiscoverOptions>();
  auto* cmd =
      root.add_subcommand("discover", "List serial ports and USB printer boards; watch hot-plug events");
  cmd->add_option("--boards", opts->boards, "Known-boards table (default: configs/boards.json)")
      ->check(input_file());
  cmd->add_flag("--watch", opts->watch, "Keep running and report USB arrivals and removals until Ctrl-C");
  cmd->add_flag("--json", opts->json, "Print the listing as JSON");
  cmd->callback([&chosen, opts] { chosen = [opts] { return run_discover(*opts); }; });
}

const CommandRegistration registration{"discover", &add_discover_command};

}  // namespace
}  // namespace moldcell::app
