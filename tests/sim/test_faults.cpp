#include <catch2/catch.hpp>

#include <moldcell/sim/simulator.hpp>

using namespace moldcell;
using namespace moldcell::sim;

TEST_CASE("fault specs parse rates, one-shot lines and values", "[sim][faults]") {
  auto spec = parse_faults(
      "corrupt=0.001, lost_ok=0.0005,resend=0.0002,stall@5000:3,disconnect@20000,thermal_runaway@1000");
  REQUIRE(spec);
  REQUIRE(spec->items.size() == 6);
  CHECK(spec->items[0].kind == FaultKind::Corrupt);
  CHECK(spec->items[0].rate == Approx(0.001));
  CHECK(spec->items[0].at_line == -1);
  CHECK(spec->items[3].kind == FaultKind::Stall);
  CHECK(spec->items[3].at_line == 5000);
  CHECK(spec->items[3].value == 3);
  CHECK(spec->items[4].value < 0);
  // Round trip through the text form.
  auto again = parse_faults(format_faults(*spec));
  REQUIRE(again);
  REQUIRE(again->items.size() == spec->items.size());
  for (std::size_t i = 0; i < spec->items.size(); ++i) {
    CHECK(again->items[i].kind == spec->items[i].kind);
    CHECK(again->items[i].rate == spec->items[i].rate);
    CHECK(again->items[i].at_line == spec->items[i].at_line);
    CHECK(again->items[i].value == spec->items[i].value);
  }
  CHECK(parse_faults("")->empty());
}

TEST_CASE("every fault kind has a spec name that parses back", "[sim][faults]") {
  for (int k = 0; k <= static_cast<int>(FaultKind::Wait); ++k) {
    const auto kind = static_cast<FaultKind>(k);
    auto spec = parse_faults(std::string(to_string(kind)) + "@7");
    REQUIRE(spec);
    CHECK(spec->items.at(0).kind == kind);
  }
}

TEST_CASE("unknown fault names are a Config error naming all of them", "[sim][faults]") {
  auto spec = parse_faults("corrupt=0.1,bitrot=0.2,lost_ok@3,gremlins@4");
  REQUIRE_FALSE(spec);
  CHECK(spec.error().code == core::ErrorCode::Config);
  CHECK(spec.error().message.find("'bitrot'") != std::string::npos);
  CHECK(spec.error().message.find("'gremlins'") != std::string::npos);
  CHECK(spec.error().message.find("'corrupt'") == std::string::npos);
}

TEST_CASE("malformed fault items are rejected", "[sim][faults]") {
  for (const char* bad : {"corrupt", "corrupt=2", "corrupt=-0.1", "stall@x", "stall@10:-1", "lost_ok=abc"}) {
    auto spec = parse_faults(bad);
    INFO(bad);
    REQUIRE_FALSE(spec);
    CHECK(spec.error().code == core::ErrorCode::Config);
  }
}
