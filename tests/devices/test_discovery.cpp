// Discovery: the boards table (configs/boards.json), port listing, USB listing and hot-plug.

#include <catch2/catch.hpp>

#include <atomic>
#include <filesystem>
#include <set>

#include <moldcell/devices/discovery.hpp>

using namespace moldcell;
using namespace moldcell::devices;

namespace {

BoardTable shipped_table() {
  auto table = BoardTable::load(std::filesystem::path(MOLDCELL_SOURCE_DIR) / "configs" / "boards.json");
  REQUIRE(table);
  return *table;
}

}  // namespace

TEST_CASE("the shipped boards table is complete and unambiguous", "[discovery]") {
  const auto table = shipped_table();
  REQUIRE(table.entries().size() >= 20);
  std::set<std::string> ids;
  for (const auto& e : table.entries()) {
    CHECK(!e.board.empty());
    CHECK(!e.printers.empty());
    CHECK(ids.insert(e.vid + ":" + e.pid).second);
  }
}

TEST_CASE("common printer boards are recognised by VID:PID", "[discovery]") {
  const auto table = shipped_table();
  struct Case {
    std::uint16_t vid, pid;
    const char* board_word;
    const char* link;
  };
  const Case cases[] = {{0x1a86, 0x7523, "CH340", "bridge"},     {0x2c99, 0x0002, "Einsy", "bridge"},
                        {0x2c99, 0x000c, "Buddy", "native"},     {0x0483, 0x5740, "STM32", "native"},
                        {0x0403, 0x6001, "FT232R", "bridge"},    {0x10c4, 0xea60, "CP210x", "bridge"},
                        {0x2341, 0x0042, "Mega 2560", "bridge"}, {0x2341, 0x003e, "Due", "native"},
                        {0x2e8a, 0x000a, "RP2040", "native"},    {0x0483, 0xdf11, "DFU", "bootloader"}};
  for (const auto& c : cases) {
    INFO(format_vid_pid(c.vid, c.pid));
    const BoardEntry* e = table.match(c.vid, c.pid);
    REQUIRE(e);
    CHECK(e->board.find(c.board_word) != std::string::npos);
    CHECK(e->link == c.link);
  }
}

TEST_CASE("an exact product id wins over the vendor-wide entry, unknown ids match nothing", "[discovery]") {
  const auto table = shipped_table();
  const BoardEntry* exact = table.match(0x2c99, 0x0002);
  const BoardEntry* vendor = table.match(0x2c99, 0x7777);
  REQUIRE(exact);
  REQUIRE(vendor);
  CHECK(exact != vendor);
  CHECK(vendor->pid == "*");
  CHECK(table.match(0x1234, 0x5678) == nullptr);
  CHECK(format_vid_pid(0x1a86, 0x7523) == "1a86:7523");
}

TEST_CASE("a bad boards table names every problem", "[discovery]") {
  auto bad = BoardTable::parse(R"({"boards": [
      {"vid": "1a86", "pid": "7523", "board": "CH340"},
      {"vid": "1a86", "pid": "7523", "board": "again"},
      {"vid": "xyz", "pid": "1", "board": "bad hex"},
      {"vid": "0403", "pid": "6001", "board": "FTDI", "colour": "blue"},
      {"vid": "0403", "pid": "6002"}]})",
                               "test.json");
  REQUIRE(!bad);
  CHECK(bad.error().code == core::ErrorCode::Config);
  const auto& m = bad.error().message;
  CHECK(m.find("repeats boards[0]") != std::string::npos);
  CHECK(m.find("\"vid\" = \"xyz\"") != std::string::npos);
  CHECK(m.find("\"pid\" = \"1\"") != std::string::npos);
  CHECK(m.find("colour") != std::string::npos);
  CHECK(m.find("boards[4]: \"board\" is required") != std::string::npos);
  CHECK(!BoardTable::parse("[1, 2]", "x.json"));
  CHECK(!BoardTable::parse("{\"boards\": [", "x.json"));
}

TEST_CASE("ports are matched against the table by their USB identity", "[discovery]") {
  const auto table = shipped_table();
  auto usb_port = [](const char* path, std::uint16_t vid, std::uint16_t pid) {
    SerialPortInfo p;
    p.path = path;
    p.transport = PortTransport::Usb;
    p.usb = UsbIdentity{};
    p.usb->vid = vid;
    p.usb->pid = pid;
    return p;
  };
  const SerialPortInfo ch340 = usb_port("/dev/ttyUSB0", 0x1a86, 0x7523);
  const SerialPortInfo mystery = usb_port("/dev/ttyACM3", 0x1234, 0x5678);
  SerialPortInfo uart;
  uart.path = "/dev/ttyS0";
  const auto found = match_boards({ch340, mystery, uart}, table);
  REQUIRE(found.size() == 3);
  REQUIRE(found[0].board);
  CHECK(found[0].board->vid == "1a86");
  CHECK(!found[1].board);
  CHECK(!found[2].board);
}

TEST_CASE("listing serial ports works on any machine and reports real device paths", "[discovery]") {
  auto ports = list_serial_ports();
  REQUIRE(ports);
  for (const auto& p : *ports) {
    INFO(p.path);
    CHECK(std::filesystem::exists(p.path));
    CHECK((p.transport == PortTransport::Usb) == p.usb.has_value());
  }
  for (std::size_t i = 1; i < ports->size(); ++i) CHECK((*ports)[i - 1].path < (*ports)[i].path);
}

TEST_CASE("USB listing and hot-plug either work or say why not", "[discovery]") {
  auto usb = list_usb_devices();
  if (!usb) {
    CHECK((usb.error().code == core::ErrorCode::Unsupported || usb.error().code == core::ErrorCode::Device));
    CHECK(!usb.error().message.empty());
  } else {
    for (const auto& d : *usb) CHECK(d.bus >= 0);
  }
  std::atomic<int> arrivals{0};
  auto watcher = UsbHotplugWatcher::start([&](const UsbEvent& e) {
    if (e.kind == UsbEvent::Kind::Arrived) ++arrivals;
  });
  if (!watcher) {
    CHECK((watcher.error().code == core::ErrorCode::Unsupported ||
           watcher.error().code == core::ErrorCode::Device));
    CHECK(!watcher.error().message.empty());
  } else {
    watcher->reset();  // stopping must join the event thread promptly
    // With report_present, every device listed above arrives once (none appear while testing).
    if (usb) CHECK(arrivals.load() <= static_cast<int>(usb->size()));
  }
  auto bad = UsbHotplugWatcher::start([](const UsbEvent&) {}, HotplugParams{true, 0x10000});
  CHECK(!bad);
}
