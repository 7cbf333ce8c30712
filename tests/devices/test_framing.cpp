// Framing, checksums, response parsing and the G-code command list: exact strings.

#include <catch2/catch.hpp>

#include <moldcell/devices/marlin_protocol.hpp>
#include <moldcell/devices/print_job.hpp>

using namespace moldcell::devices;

TEST_CASE("frame_line matches the reference checksum vectors", "[devices][framing]") {
  CHECK(frame_line(0, "M110 N0") == "N0 M110 N0*125\n");
  CHECK(frame_line(1, "M115") == "N1 M115*39\n");
  CHECK(frame_line(2, "M21") == "N2 M21*18\n");
  CHECK(frame_line(3, "M155 S2") == "N3 M155 S2*96\n");
  CHECK(frame_line(6, "M105") == "N6 M105*33\n");
  CHECK(frame_line(300, "G28") == "N300 G28*16\n");
  CHECK(frame_line(301, "M109 S210") == "N301 M109 S210*105\n");
  CHECK(frame_line(12, "G1 X1 Y-11 Z2 F12000") == "N12 G1 X1 Y-11 Z2 F12000*27\n");
  CHECK(frame_line(102472, "G1 X72.139 Y70.394 E0.00418") == "N102472 G1 X72.139 Y70.394 E0.00418*90\n");
  CHECK(checksum("") == 0);
}

TEST_CASE("ok forms are parsed with their payload", "[devices][parse]") {
  auto r = parse_response("ok");
  CHECK(r.kind == ResponseKind::Ok);
  CHECK(!r.ok_line);
  r = parse_response("ok N10333 P0 B0");
  REQUIRE(r.kind == ResponseKind::Ok);
  CHECK(r.ok_line == 10333u);
  CHECK(r.planner_free == 0);
  CHECK(r.buffer_free == 0);
  r = parse_response("ok N12 P15 B3");
  CHECK(r.ok_line == 12u);
  CHECK(r.planner_free == 15);
  CHECK(r.buffer_free == 3);
  r = parse_response("ok 12");
  CHECK(r.ok_line == 12u);
  CHECK(!r.buffer_free);
  r = parse_response("ok T:210.3 /210.0 B:60.1 /60.0 @:64 B@:0");
  CHECK(r.kind == ResponseKind::Ok);
  CHECK(!r.ok_line);
  CHECK(!r.buffer_free);  // "B:" is the bed, not ADVANCED_OK's B
  REQUIRE(r.temperatures.hotend_c);
  CHECK(*r.temperatures.hotend_c == Approx(210.3));
  CHECK(*r.temperatures.hotend_target_c == Approx(210.0));
  CHECK(*r.temperatures.bed_c == Approx(60.1));
  CHECK(*r.temperatures.bed_target_c == Approx(60.0));
  CHECK(parse_response("okay").kind != ResponseKind::Ok);
}

TEST_CASE("every resend syntax names the same line (F7)", "[devices][parse]") {
  for (const char* s : {"Resend: 2", "Resend:2", "Resend: N:2", "rs 2", "rs N2 Expected checksum 67"}) {
    INFO(s);
    const auto r = parse_response(s);
    REQUIRE(r.kind == ResponseKind::Resend);
    CHECK(r.resend_line == 2u);
  }
  CHECK(parse_response("Resend: x").kind == ResponseKind::Other);
}

TEST_CASE("errors are classified as the reference table says", "[devices][parse]") {
  auto cls = [](const char* s) { return parse_response(s).error_class; };
  CHECK(cls("Error:Line Number is not Last Line Number+1, Last Line: 1") == ErrorClass::CommResend);
  CHECK(cls("Error: Expected Line 1 got 2") == ErrorClass::CommResend);
  CHECK(cls("!! expected line 1 got 2") == ErrorClass::CommResend);
  CHECK(cls("Error:checksum mismatch, Last Line: 100") == ErrorClass::CommResend);
  CHECK(cls("Error: Wrong checksum") == ErrorClass::CommResend);
  CHECK(cls("Error:No Checksum with line number, Last Line: 1") == ErrorClass::CommResend);
  CHECK(cls("Error: Missing checksum") == ErrorClass::CommResend);
  CHECK(cls("Error:No Line Number with checksum, Last Line: 1") == ErrorClass::CommNoResend);
  CHECK(cls("Error:volume.init failed") == ErrorClass::Sd);
  CHECK(cls("Error:open failed, File: x.gco") == ErrorClass::Sd);
  CHECK(cls("Error:Unknown command: \"ABC\"") == ErrorClass::UnknownCommand);
  CHECK(cls("Error:Printer halted. kill() called!") == ErrorClass::Fatal);
  CHECK(cls("Error:Thermal Runaway, system stopped! Heater_ID: bed") == ErrorClass::Fatal);
  CHECK(cls("Error:MINTEMP triggered, system stopped! Heater_ID: E0") == ErrorClass::Fatal);
  CHECK(cls("fatal: heater decoupled") == ErrorClass::Fatal);
  CHECK(cls("!! Lost communication with MCU 'mcu'") == ErrorClass::Fatal);
  CHECK(cls("Error:Printer stopped due to errors. Fix the error and use M999 to restart.") ==
        ErrorClass::Stopped);
  CHECK(cls("Error:something new") == ErrorClass::Unknown);
}

TEST_CASE("other responses are recognised", "[devices][parse]") {
  CHECK(parse_response("echo:busy: processing").kind == ResponseKind::Busy);
  CHECK(parse_response("busy: paused for user").kind == ResponseKind::Busy);
  CHECK(parse_response("wait").kind == ResponseKind::Wait);
  CHECK(parse_response("start").kind == ResponseKind::Start);
  auto cap = parse_response("Cap:AUTOREPORT_TEMP:1");
  CHECK(cap.kind == ResponseKind::Capability);
  CHECK(cap.name == "AUTOREPORT_TEMP");
  CHECK(cap.flag);
  CHECK_FALSE(parse_response("Cap:EEPROM:0").flag);
  auto act = parse_response("//action:pause");
  CHECK(act.kind == ResponseKind::Action);
  CHECK(act.name == "pause");
  CHECK(parse_response("//action:prompt_begin Filament runout").name == "prompt_begin");
  auto t = parse_response("T:24.50 /0.00 B:23.90 /0.00 @:0 B@:0");
  CHECK(t.kind == ResponseKind::Temperature);
  CHECK(*t.temperatures.hotend_c == Approx(24.5));
  CHECK(*t.temperatures.bed_c == Approx(23.9));
  CHECK(parse_response("FIRMWARE_NAME:Marlin 2.1.2 PROTOCOL_VERSION:1.0").kind == ResponseKind::FirmwareInfo);
  CHECK(parse_response("echo:SD card ok").kind == ResponseKind::Other);
}

TEST_CASE("line hygiene: NULs, CR, Latin-1, glued oks (F26)", "[devices][parse]") {
  bool nul = false;
  CHECK(clean_line(std::string("ok\r", 3), &nul) == "ok");
  CHECK_FALSE(nul);
  CHECK(clean_line(std::string("\0\0ok \r", 6), &nul) == "ok");
  CHECK(nul);
  CHECK(clean_line("start\x80") == "start?");
  CHECK(clean_line("  T:20 /0  ") == "T:20 /0");
  CHECK(split_glued("File deleted:x.gcook") == std::vector<std::string>{"File deleted:x.gco", "ok"});
  CHECK(split_glued("okecho:busy: processing") == std::vector<std::string>{"ok", "echo:busy: processing"});
  CHECK(split_glued("echo:SD card ok") == std::vector<std::string>{"echo:SD card ok"});
  CHECK(split_glued("echo:look") == std::vector<std::string>{"echo:look"});
  CHECK(split_glued("T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0ok") ==
        std::vector<std::string>{"T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0", "ok"});
  CHECK(split_glued("T:20.0 /0.0 B@:0ok N12 P0 B3") ==
        std::vector<std::string>{"T:20.0 /0.0 B@:0", "ok N12 P0 B3"});
  CHECK(split_glued("ok N12 P1 B3") == std::vector<std::string>{"ok N12 P1 B3"});
}

TEST_CASE("a G-code program becomes its command list", "[devices][gcode]") {
  const auto p = parse_gcode_commands(
      "; header\n"
      "G28 ; home\n"
      "\n"
      "   \t\n"
      "G1 X10 Y10 F3000\r\n"
      "N7 M105*33\n"
      ";LAYER:1\n"
      "  M104 S210  \n");
  REQUIRE(p.commands == std::vector<std::string>{"G28", "G1 X10 Y10 F3000", "M105", "M104 S210"});
  CHECK(p.source_lines == std::vector<std::uint32_t>{2, 5, 6, 8});
  CHECK(parse_gcode_commands("").commands.empty());
  CHECK(parse_gcode_commands("G1 X1").commands == std::vector<std::string>{"G1 X1"});
}
