// The built-in casting materials are the shipped profile files, field by field: `moldcell plan`
// without --silicone/--resin plans with exactly what configs/materials/ says, so a sheet, a
// second plan or a person reading the file all see the same figures.

#include <catch2/catch.hpp>

#include <filesystem>
#include <set>
#include <string>
#include <variant>

#include <moldcell/core/config.hpp>
#include <moldcell/core/profiles.hpp>

using namespace moldcell;

namespace {

// Compares the shipped file with `builtin` key by key: the file must spell out every field of
// the profile (none left to the reader's defaults, which would make the comparison vacuous), and
// every value read back must equal the built-in one.
void check_equal_to_file(const char* file, const core::CastingMaterialProfile& builtin) {
  const std::filesystem::path path = std::filesystem::path(MOLDCELL_SOURCE_DIR) / "configs/materials" / file;
  INFO(path.string());
  auto raw = core::read_json_file(path);
  REQUIRE(raw);
  auto loaded = core::load_material_profile(path);
  REQUIRE(loaded);
  const auto* cast = std::get_if<core::CastingMaterialProfile>(&*loaded);
  REQUIRE(cast);
  const nlohmann::json want = core::to_json(builtin);
  const nlohmann::json got = core::to_json(*cast);
  std::set<std::string> file_keys, profile_keys;
  for (const auto& [key, value] : raw->items()) file_keys.insert(key);
  for (const auto& [key, value] : want.items()) profile_keys.insert(key);
  CHECK(file_keys == profile_keys);
  REQUIRE(got.size() == want.size());
  for (const auto& [key, value] : want.items()) {
    INFO(key);
    CHECK(got.at(key) == value);
  }
}

}  // namespace

TEST_CASE("the built-in silicone is configs/materials/silicone_platinum_25a.json", "[config][profiles]") {
  check_equal_to_file("silicone_platinum_25a.json", core::default_silicone());
  // The struct's defaults are that silicone, so `CastingMaterialProfile{}` means the same thing.
  CHECK(core::to_json(core::CastingMaterialProfile{}) == core::to_json(core::default_silicone()));
  CHECK(core::default_silicone().kind == "silicone");
}

TEST_CASE("the built-in resin is configs/materials/epoxy_resin.json", "[config][profiles]") {
  check_equal_to_file("epoxy_resin.json", core::default_resin());
  CHECK(core::default_resin().kind == "resin");
  // Not the silicone's values with another name: the comparison above looked at real figures.
  CHECK(core::default_resin().pot_life_min != core::default_silicone().pot_life_min);
}
