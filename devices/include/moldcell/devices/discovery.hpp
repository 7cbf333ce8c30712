#pragma once
// Discovery: which serial ports exist, which USB chip or board sits behind each, and which printer
// that board usually belongs to (configs/boards.json); plus USB hot-plug events while a program runs.
//
// Almost every printer is a CDC-ACM device (ttyACM*) or a CH340/FTDI/CP210x bridge (ttyUSB*), so
// ports come from the kernel tty list (libserialport) and USB identities from its sysfs metadata.
// Hot-plug uses libusb's callbacks on a thread of its own. Neither library leaks into this header.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <moldcell/core/config.hpp>
#include <moldcell/core/error.hpp>

namespace moldcell::devices {

/// What a USB device says about itself. Strings are empty when the device has none or when
/// they cannot be read (permissions).
struct UsbIdentity {
  std::uint16_t vid = 0;
  std::uint16_t pid = 0;
  std::string manufacturer;
  std::string product;
  std::string serial_number;
  /// Bus number and device address; -1 when unknown.
  int bus = -1;
  int address = -1;
};

/// "1a86:7523".
std::string format_vid_pid(std::uint16_t vid, std::uint16_t pid);

enum class PortTransport { Native, Usb, Bluetooth };
std::string_view to_string(PortTransport t);

struct SerialPortInfo {
  /// Device path, e.g. /dev/ttyACM0.
  std::string path;
  /// A /dev/serial/by-id/ link to this port when udev made one (stable across re-plugging).
  std::string stable_path;
  /// The kernel's or libserialport's one-line description.
  std::string description;
  PortTransport transport = PortTransport::Native;
  /// Present for USB ports.
  std::optional<UsbIdentity> usb;
};

/// One row of the known-boards table: a USB VID:PID (or a whole vendor) and what it usually is.
struct BoardEntry {
  /// Vendor id, four hex digits ("1a86").
  std::string vid;
  /// Product id, four hex digits, or "*" for any product of the vendor.
  std::string pid = "*";
  /// Board or bridge chip, e.g. "Einsy RAMBo (ATmega2560, native USB)".
  std::string board;
  /// Printers usually built on it, e.g. "Prusa i3 MK3/MK3S".
  std::string printers;
  /// "native" (the MCU speaks USB; no reset on open), "bridge" (a USB–UART chip; opening usually
  /// resets the MCU through DTR) or "bootloader" (a DFU/flashing mode, not a printer link).
  std::string link = "bridge";
  /// Why it matters or what to watch out for (latency timer, clones, reset on open).
  std::string notes;
};
void describe(BoardEntry& e, core::FieldVisitor& v);

class BoardTable {
 public:
  /// Reads `{"boards": [BoardEntry...]}`. Errors: FileNotFound, Config (bad hex, duplicates,
  /// unknown keys; every problem is named).
  static core::Result<BoardTable> load(const std::filesystem::path& path);
  /// The same from JSON text; `context` names the source in messages.
  static core::Result<BoardTable> parse(std::string_view json_text, const std::string& context);

  /// The entry for this exact VID:PID, else the vendor-wide ("*") entry, else nullptr.
  const BoardEntry* match(std::uint16_t vid, std::uint16_t pid) const;
  const std::vector<BoardEntry>& entries() const { return entries_; }

 private:
  struct Key {
    std::uint16_t vid;
    int pid;  // -1 = any
  };
  std::vector<BoardEntry> entries_;
  std::vector<Key> keys_;
};

/// The serial ports the kernel knows, sorted by path. An empty list is not an error.
/// Errors: Device when the port list cannot be read at all.
core::Result<std::vector<SerialPortInfo>> list_serial_ports();

/// A serial port with the table row its USB identity matched (if any).
struct DiscoveredPort {
  SerialPortInfo port;
  std::optional<BoardEntry> board;
};
std::vector<DiscoveredPort> match_boards(const std::vector<SerialPortInfo>& ports, const BoardTable& table);

/// Every attached USB device (hubs included), through libusb. Errors: Unsupported when libusb has
/// no access to USB here (no usbfs in a container), Device on other libusb failures.
core::Result<std::vector<UsbIdentity>> list_usb_devices();

struct UsbEvent {
  enum class Kind { Arrived, Left };
  Kind kind = Kind::Arrived;
  /// For Left, the identity recorded when the device arrived (strings empty if it was already
  /// attached before watching began and `report_present` was false).
  UsbIdentity device;
};

struct HotplugParams {
  /// Report the devices already attached as Arrived events when watching starts; default true.
  bool report_present = true;
  /// Only devices of this vendor id (0 = any); default 0.
  int vid = 0;
};

/// Watches USB arrivals and removals on a thread of its own until destroyed. The callback runs on
/// that thread; it must not block for long.
class UsbHotplugWatcher {
 public:
  using Callback = std::function<void(const UsbEvent&)>;
  /// Errors: Unsupported when this libusb or system has no hot-plug support (no usbfs, no
  /// netlink/udev), Device on other libusb failures.
  static core::Result<std::unique_ptr<UsbHotplugWatcher>> start(Callback on_event, HotplugParams params = {});
  ~UsbHotplugWatcher();
  UsbHotplugWatcher(const UsbHotplugWatcher&) = delete;
  UsbHotplugWatcher& operator=(const UsbHotplugWatcher&) = delete;

  struct Impl;

 private:
  explicit UsbHotplugWatcher(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace moldcell::devices
