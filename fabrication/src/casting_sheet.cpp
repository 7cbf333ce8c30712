// The casting sheet (casting_sheet.hpp): the steps are built once from the plan's data and the
// pictures, then written three ways (HTML, Markdown, JSON), so the three always agree.

#include <moldcell/fabrication/casting_sheet.hpp>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <moldcell/core/atomic_file.hpp>
#include <moldcell/core/config.hpp>

#include "sheet_data.hpp"
#include "sheet_pictures.hpp"

namespace moldcell::fabrication {
namespace {

using nlohmann::json;
using namespace sheet;

/// One figure of a step, kept as a number (JSON) and shown as text (HTML, Markdown).
struct Quantity {
  std::string key;    ///< JSON name, unit in it: "silicone_1_volume_ml"
  std::string label;  ///< "Silicone piece 1"
  double value = 0;
  std::string unit;  ///< "mL", "g", "min", "°", "s", "m"
  std::string text;  ///< value and unit as shown
};

struct Table {
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;
};

struct Step {
  std::string id;
  std::string title;
  std::vector<std::string> text;  ///< paragraphs
  std::vector<Quantity> quantities;
  std::optional<Table> table;
  std::vector<std::size_t> pictures;  ///< indices into Sheet::pictures
  std::vector<std::string> warnings;
};

struct Sheet {
  std::string title;
  std::vector<std::string> warnings;  ///< shown prominently at the top
  std::vector<Picture> pictures;
  std::size_t overview = SIZE_MAX;  ///< picture shown under the title
  std::vector<Step> steps;
  json data;  ///< the structured figures (print list, silicone, resin, pour) for casting_sheet.json
};

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

std::string amount(double v, std::string_view unit) {
  return std::abs(v) >= 100 ? fmt::format("{:.0f} {}", v, unit) : fmt::format("{:.1f} {}", v, unit);
}

std::string duration(double s) {
  const long t = std::lround(s);
  if (t >= 3600) return fmt::format("{} h {:02} min", t / 3600, (t / 60) % 60);
  return fmt::format("{} min {:02} s", t / 60, t % 60);
}

std::string minutes(double min) {
  if (min >= 120) return fmt::format("{:g} min ({:g} h)", min, std::round(min / 6) / 10);
  return fmt::format("{:g} min", min);
}

Quantity qty(std::string key, std::string label, double value, std::string unit) {
  std::string text;
  if (unit == "min")
    text = minutes(value);
  else if (unit == "°")
    text = fmt::format("{:g}°", std::round(value * 10) / 10);
  else if (unit == "s")
    text = duration(value);
  else if (unit == "m")
    text = fmt::format("{:.2f} m", value);
  else
    text = amount(value, unit);
  return {std::move(key), std::move(label), value, std::move(unit), std::move(text)};
}

std::string vec_text(const core::Vec3& v) {
  return fmt::format("({:.1f}, {:.1f}, {:.1f})", v.x, v.y, v.z);
}

json vec_json(const core::Vec3& v) {
  return json::array({v.x, v.y, v.z});
}

// A and B of `total_g` from the plan's own split of the cavity mass (the mix ratio by weight).
std::pair<double, double> split(const Cast& c, double total_g) {
  const double ab = c.part_a_g + c.part_b_g;
  if (ab <= 0) return {0, 0};
  return {total_g * c.part_a_g / ab, total_g * c.part_b_g / ab};
}

std::string ratio_text(const Cast& c) {
  if (c.part_b_g <= 0) return "unknown";
  const double r = c.part_a_g / c.part_b_g;
  return fmt::format("{:g}A : 1B by weight", std::round(r * 100) / 100);
}

class SheetBuilder {
 public:
  SheetBuilder(const SheetData& d, PictureMaker& pictures, bool have_gcode)
      : d_(d), pictures_(pictures), have_gcode_(have_gcode) {}

  core::Result<Sheet> build() {
    s_.title = fmt::format("Casting sheet: {}", d_.model_file.stem().string());
    warnings();
    if (auto r = picture(pictures_.overview()); !r) return tl::unexpected(r.error());
    s_.overview = s_.pictures.size() - 1;
    for (auto step :
         {&SheetBuilder::print_step, &SheetBuilder::container_steps, &SheetBuilder::silicone_mix_step,
          &SheetBuilder::silicone_pour_steps, &SheetBuilder::silicone_cure_step,
          &SheetBuilder::silicone_demold_steps, &SheetBuilder::composite_step, &SheetBuilder::resin_mix_step,
          &SheetBuilder::resin_pour_step, &SheetBuilder::resin_cure_step, &SheetBuilder::cast_demold_step})
      if (auto r = (this->*step)(); !r) return tl::unexpected(r.error());
    return std::move(s_);
  }

 private:
  // Adds a rendered picture and returns its index.
  core::Result<std::size_t> picture(core::Result<Picture> p) {
    if (!p) return tl::unexpected(p.error());
    s_.pictures.push_back(std::move(*p));
    return s_.pictures.size() - 1;
  }

  void warnings() {
    if (!d_.checks_pass) {
      s_.warnings.push_back(
          "The plan's checks failed: this mold may not work as planned. Fix the plan (see plan.json, "
          "mold.checks) before printing, or print knowing the defects below.");
      for (const auto& f : d_.check_failures) s_.warnings.push_back("Failed check: " + f);
    }
    for (const auto& w : d_.plan_warnings) s_.warnings.push_back("Plan: " + w);
    for (const auto& w : d_.material_warnings) s_.warnings.push_back(w);
    // Only a plan.json written before plan.json carried its materials lacks them.
    if (!d_.silicone_material.profile)
      s_.warnings.push_back(
          fmt::format("Pot life and cure time of the silicone \"{}\" are not in plan.json (an older plan): "
                      "take them from its data sheet, give its profile with --silicone, or plan it again.",
                      d_.silicone_material.name));
    if (!d_.resin_material.profile)
      s_.warnings.push_back(
          fmt::format("Pot life and cure time of the resin \"{}\" are not in plan.json (an older plan): "
                      "take them from its data sheet, give its profile with --resin, or plan it again.",
                      d_.resin_material.name));
    if (d_.model_path.empty())
      s_.warnings.push_back(
          fmt::format("The model {} was not found: the last picture shows the mold without the cast.",
                      d_.model_file.string()));
  }

  core::Result<void> print_step() {
    Step st;
    st.id = "print";
    st.title = "Print the parts";
    Table t;
    t.columns = {"Part", "G-code", "Printer", "Print time", "Filament", "Volume", "Size on the bed"};
    json list = json::array();
    double total_s = 0, total_m = 0, total_g = 0;
    bool all_sliced = true, all_grams = true;
    std::vector<std::string> missing;
    for (const auto& p : d_.parts) {
      if (!p.printed) continue;
      const core::Vec3 sz = p.print_size_mm;
      const std::string size = fmt::format("{:.0f} × {:.0f} × {:.0f} mm", sz.x, sz.y, sz.z);
      json row{{"part", p.name},
               {"file", p.file},
               {"volume_mm3", p.volume_mm3},
               {"volume_cm3", p.volume_mm3 / 1000},
               {"print_size_mm", vec_json(sz)},
               {"fits", p.fits}};
      if (p.gcode) {
        const auto& g = *p.gcode;
        total_s += g.print_time_s;
        total_m += g.filament_m;
        if (g.filament_g)
          total_g += *g.filament_g;
        else
          all_grams = false;
        row["gcode"] = g.file.filename().string();
        row["printer"] = g.printer;
        row["filament"] = g.filament;
        row["print_time_s"] = g.print_time_s;
        row["filament_m"] = g.filament_m;
        row["filament_g"] = g.filament_g ? json(*g.filament_g) : json(nullptr);
        row["layers"] = g.layers;
        t.rows.push_back({p.name, g.file.filename().string(), g.printer.empty() ? "not named" : g.printer,
                          duration(g.print_time_s),
                          g.filament_g ? fmt::format("{:.2f} m ({:.1f} g)", g.filament_m, *g.filament_g)
                                       : fmt::format("{:.2f} m", g.filament_m),
                          amount(p.volume_mm3 / 1000, "cm³"), size});
      } else {
        all_sliced = false;
        missing.push_back(p.name);
        row["gcode"] = nullptr;
        t.rows.push_back({p.name, "not sliced", "", "after slicing", "after slicing",
                          amount(p.volume_mm3 / 1000, "cm³"), size});
      }
      if (!p.fits)
        st.warnings.push_back(
            fmt::format("{} does not fit the printer the plan was made for ({}).", p.name, d_.plan_printer));
      list.push_back(std::move(row));
    }
    s_.data["print_list"] = list;
    st.table = std::move(t);
    st.text.push_back(
        "Print each part from its G-code. The picture shows the parts as the plan placed them on the bed "
        "(sizes in the table); the slicer may turn a part again, and its G-code is what prints. Remove brim "
        "and supports, and clean the faces that touch silicone: they shape it.");
    if (!have_gcode_) {
      st.text.push_back(
          "Print times and filament come after slicing: slice each part (moldcell slice PLAN/shell_1.stl -o "
          "GCODE/shell_1.gcode, and so on), then make this sheet again with --gcode GCODE.");
    } else if (!missing.empty()) {
      std::string names;
      for (const auto& n : missing) names += (names.empty() ? "" : ", ") + n;
      st.warnings.push_back(fmt::format("No G-code for {}: its time and filament are not known.", names));
    }
    for (const auto& f : d_.gcode_unmatched)
      st.warnings.push_back(fmt::format("{} names no part of the plan and is not on this sheet.", f));
    if (have_gcode_ && all_sliced) {
      st.quantities.push_back(qty("print_time_s", "Print time, all parts one after another", total_s, "s"));
      st.quantities.push_back(qty("filament_m", "Filament, all parts", total_m, "m"));
      if (all_grams) st.quantities.push_back(qty("filament_g", "Filament mass, all parts", total_g, "g"));
    }
    auto pic = picture(pictures_.print_parts());
    if (!pic) return tl::unexpected(pic.error());
    st.pictures.push_back(*pic);
    s_.steps.push_back(std::move(st));
    return {};
  }

  core::Result<void> container_steps() {
    for (const auto& piece : d_.pieces) {
      const int i = piece.piece;
      Step st;
      st.id = fmt::format("container_{}", i);
      st.title = fmt::format("Assemble container {0}: shell {0} and metamold {0}", i);
      st.text.push_back(fmt::format(
          "Set metamold {0} into shell {0} along the green arrow until it seats on the keys. The space left "
          "between them is the shape of silicone piece {0}.",
          i));
      st.text.push_back(
          "Seal the seam between the two parts on the outside (tape or a bead of hot glue) so that no "
          "silicone runs out; leave the funnel open.");
      st.quantities.push_back(qty(fmt::format("silicone_{}_volume_ml", i),
                                  fmt::format("Space to fill, piece {}", i), piece.cast.volume_ml, "mL"));
      auto pic = picture(pictures_.container(i));
      if (!pic) return tl::unexpected(pic.error());
      st.pictures.push_back(*pic);
      s_.steps.push_back(std::move(st));
    }
    return {};
  }

  core::Result<void> silicone_mix_step() {
    Step st;
    st.id = "silicone_mix";
    st.title = "Mix the silicone";
    const auto& m = d_.silicone_material;
    json pieces = json::array();
    for (const auto& p : d_.pieces) {
      const auto [a, b] = split(p.cast, p.cast.mix_g);
      const std::string k = fmt::format("silicone_{}", p.piece);
      const std::string l = fmt::format("Piece {}", p.piece);
      st.quantities.push_back(qty(k + "_volume_ml", l + ": volume", p.cast.volume_ml, "mL"));
      st.quantities.push_back(qty(k + "_mass_g", l + ": mass (A + B)", p.cast.mass_g, "g"));
      st.quantities.push_back(qty(k + "_part_a_g", l + ": part A", p.cast.part_a_g, "g"));
      st.quantities.push_back(qty(k + "_part_b_g", l + ": part B", p.cast.part_b_g, "g"));
      st.quantities.push_back(qty(k + "_mix_g", l + ": mix with waste allowance", p.cast.mix_g, "g"));
      st.quantities.push_back(qty(k + "_mix_a_g", l + ": weigh part A", a, "g"));
      st.quantities.push_back(qty(k + "_mix_b_g", l + ": weigh part B", b, "g"));
      pieces.push_back({{"piece", p.piece},
                        {"volume_ml", p.cast.volume_ml},
                        {"mass_g", p.cast.mass_g},
                        {"part_a_g", p.cast.part_a_g},
                        {"part_b_g", p.cast.part_b_g},
                        {"mix_g", p.cast.mix_g},
                        {"mix_a_g", a},
                        {"mix_b_g", b}});
    }
    json silicone{{"material", m.name},
                  {"total_ml", d_.silicone_total_ml},
                  {"mix_ratio", ratio_text(d_.pieces.front().cast)},
                  {"pieces", pieces}};
    st.quantities.push_back(qty("silicone_total_ml", "Both pieces", d_.silicone_total_ml, "mL"));
    st.text.push_back(fmt::format("Silicone: {}, mixed {}.", m.name, ratio_text(d_.pieces.front().cast)));
    std::string life;
    if (m.profile) {
      st.quantities.push_back(qty("silicone_pot_life_min", "Pot life", m.profile->pot_life_min, "min"));
      life = fmt::format(" within its pot life of {}", minutes(m.profile->pot_life_min));
    } else {
      st.warnings.push_back(
          "Pot life not known (see the warning at the top): check the silicone's data sheet.");
    }
    st.text.push_back(fmt::format(
        "Mix one batch per piece, just before pouring it, and pour it{}: weigh part A, add part B, stir "
        "slowly scraping the sides and bottom until the colour is even. The batch is the piece's silicone "
        "plus the waste allowance that stays in the cup.",
        life));
    if (m.profile && m.profile->degas)
      st.text.push_back("Degas the mixed silicone under vacuum until it stops rising and falls back.");
    add_times(silicone, m);
    s_.data["silicone"] = silicone;
    s_.steps.push_back(std::move(st));
    return {};
  }

  core::Result<void> silicone_pour_steps() {
    for (const auto& piece : d_.pieces) {
      const int i = piece.piece;
      const Pour& pour = d_.silicone_pours[static_cast<std::size_t>(i - 1)];
      Step st;
      st.id = fmt::format("silicone_pour_{}", i);
      st.title = fmt::format("Pour silicone piece {}", i);
      int vents = 0, pockets = 0;
      for (const auto& c : d_.channels) vents += c.container == i && c.kind == "silicone_vent";
      for (const auto& t : pour.traps) pockets += t.vent < 0;
      st.text.push_back(
          fmt::format("Stand container {} as pictured, funnel up, then tilt it by {:g}° so that the orange "
                      "arrow points straight up instead of the grey one.",
                      i, pour.tilt_deg));
      st.text.push_back(fmt::format(
          "Pour {} of mixed silicone slowly, in a thin stream, into the funnel (red arrow) until it reaches "
          "the top of the funnel{}.",
          amount(piece.cast.volume_ml, "mL"), vents > 0 ? " and shows in the vents (blue dots)" : ""));
      if (pockets > 0)
        st.text.push_back(fmt::format(
            "{} air pocket{} (magenta dots) no vent can reach: the tilt lets the air rise out of {}. Tap the "
            "container gently after pouring.",
            pockets, pockets == 1 ? "" : "s", pockets == 1 ? "it" : "them"));
      st.quantities.push_back(qty(fmt::format("silicone_{}_pour_ml", i), "Pour", piece.cast.volume_ml, "mL"));
      st.quantities.push_back(qty(fmt::format("silicone_{}_tilt_deg", i), "Tilt", pour.tilt_deg, "°"));
      s_.data["pour"]["silicone"].push_back(pour_json(pour, vents, pockets));
      auto pic = picture(pictures_.silicone_pour(i));
      if (!pic) return tl::unexpected(pic.error());
      st.pictures.push_back(*pic);
      s_.steps.push_back(std::move(st));
    }
    return {};
  }

  core::Result<void> silicone_cure_step() {
    return cure_step("silicone", d_.silicone_material, "both containers",
                     " at room temperature before demolding");
  }

  core::Result<void> silicone_demold_steps() {
    for (const auto& piece : d_.pieces) {
      const int i = piece.piece;
      Step st;
      st.id = fmt::format("silicone_demold_{}", i);
      st.title = fmt::format("Demold silicone piece {0} from metamold {0}", i);
      st.text.push_back(
          fmt::format("Remove the seal. Pull metamold {0} out along the green arrow, peeling the silicone "
                      "off its thin fins (the membranes that will part the mold) slowly, from the funnel "
                      "side onwards. Silicone piece {0} stays in shell {0}.",
                      i));
      st.text.push_back("Cut the silicone that filled the funnel flush with the shell.");
      if (!piece.slits_mm.empty())
        st.text.push_back(
            fmt::format("Piece {} has {} slit{} (yellow dots) that let it come off the model: check with a "
                        "knife that each is cut through.",
                        i, piece.slits_mm.size(), piece.slits_mm.size() == 1 ? "" : "s"));
      auto pic = picture(pictures_.silicone_demold(i));
      if (!pic) return tl::unexpected(pic.error());
      st.pictures.push_back(*pic);
      s_.steps.push_back(std::move(st));
    }
    return {};
  }

  core::Result<void> composite_step() {
    Step st;
    st.id = "composite";
    st.title = "Assemble the composite mold";
    st.text.push_back(
        "Close the two halves along the green arrows: shell 1 holding silicone piece 1 onto shell 2 holding "
        "silicone piece 2, keys into their holes, until the silicone pieces press together along the parting "
        "line. Clamp or tape the shells together.");
    st.quantities.push_back(qty("cavity_ml", "Cavity (the cast)", d_.model_volume_ml, "mL"));
    auto pic = picture(pictures_.composite_assembly());
    if (!pic) return tl::unexpected(pic.error());
    st.pictures.push_back(*pic);
    s_.steps.push_back(std::move(st));
    return {};
  }

  core::Result<void> resin_mix_step() {
    Step st;
    st.id = "resin_mix";
    st.title = "Mix the resin";
    const auto& m = d_.resin_material;
    const Cast& c = d_.resin;
    const auto [a, b] = split(c, c.mix_g);
    st.quantities.push_back(qty("resin_volume_ml", "Volume (cavity, sprue and vents)", c.volume_ml, "mL"));
    st.quantities.push_back(qty("resin_mass_g", "Mass (A + B)", c.mass_g, "g"));
    st.quantities.push_back(qty("resin_part_a_g", "Part A", c.part_a_g, "g"));
    st.quantities.push_back(qty("resin_part_b_g", "Part B", c.part_b_g, "g"));
    st.quantities.push_back(qty("resin_mix_g", "Mix with waste allowance", c.mix_g, "g"));
    st.quantities.push_back(qty("resin_mix_a_g", "Weigh part A", a, "g"));
    st.quantities.push_back(qty("resin_mix_b_g", "Weigh part B", b, "g"));
    json resin{{"material", m.name},
               {"volume_ml", c.volume_ml},
               {"mass_g", c.mass_g},
               {"part_a_g", c.part_a_g},
               {"part_b_g", c.part_b_g},
               {"mix_g", c.mix_g},
               {"mix_a_g", a},
               {"mix_b_g", b},
               {"mix_ratio", ratio_text(c)},
               {"model_volume_ml", d_.model_volume_ml}};
    st.text.push_back(fmt::format("Resin: {}, mixed {}.", m.name, ratio_text(c)));
    if (m.profile) {
      st.quantities.push_back(qty("resin_pot_life_min", "Pot life", m.profile->pot_life_min, "min"));
      st.text.push_back(fmt::format("Weigh part A, add part B and stir slowly; pour within {}.",
                                    minutes(m.profile->pot_life_min)));
      if (m.profile->degas) st.text.push_back("Degas the mixed resin under vacuum before pouring.");
      if (m.profile->peak_exotherm_c > 0)
        st.warnings.push_back(fmt::format(
            "The resin can reach {:g} °C while curing: printed shells soften near their heat-deflection "
            "temperature (PLA about 55 °C). Pour in thin layers or use a slower resin if that is close.",
            m.profile->peak_exotherm_c));
    } else {
      st.text.push_back(
          "Weigh part A, add part B and stir slowly; pour within the pot life of its data sheet.");
      st.warnings.push_back("Pot life not known (see the warning at the top).");
    }
    add_times(resin, m);
    s_.data["resin"] = resin;
    s_.steps.push_back(std::move(st));
    return {};
  }

  core::Result<void> resin_pour_step() {
    Step st;
    st.id = "resin_pour";
    st.title = "Pour the resin";
    const Pour& pour = d_.resin_pour;
    int vents = 0, pockets = 0;
    for (const auto& c : d_.channels) vents += c.kind == "resin_vent";
    for (const auto& t : pour.traps) pockets += t.vent < 0;
    st.text.push_back(
        fmt::format("Stand the closed mold as pictured, sprue up, then tilt it by {:g}° so that the orange "
                    "arrow points straight up instead of the grey one.",
                    pour.tilt_deg));
    st.text.push_back(fmt::format(
        "Pour the resin slowly into the sprue (red arrow), letting it run down one side, until it rises in "
        "the sprue{}.",
        vents > 0 ? fmt::format(" and in the {} vent{} (blue dots)", vents, vents == 1 ? "" : "s") : ""));
    if (pockets > 0)
      st.text.push_back(
          fmt::format("{} air pocket{} (magenta dots) no vent can reach: the tilt lets the air rise out. Tap "
                      "the mold gently.",
                      pockets, pockets == 1 ? "" : "s"));
    st.quantities.push_back(qty("resin_pour_ml", "Pour", d_.resin.volume_ml, "mL"));
    st.quantities.push_back(qty("resin_tilt_deg", "Tilt", pour.tilt_deg, "°"));
    s_.data["pour"]["resin"] = pour_json(pour, vents, pockets);
    auto pic = picture(pictures_.resin_pour());
    if (!pic) return tl::unexpected(pic.error());
    st.pictures.push_back(*pic);
    s_.steps.push_back(std::move(st));
    return {};
  }

  core::Result<void> resin_cure_step() { return cure_step("resin", d_.resin_material, "the mold", ""); }

  // "Let the silicone (resin) cure": what stands as poured, for the profile's cure time.
  core::Result<void> cure_step(const std::string& what, const Material& m, const std::string& standing,
                               const std::string& tail) {
    Step st;
    st.id = what + "_cure";
    st.title = "Let the " + what + " cure";
    if (m.profile) {
      st.quantities.push_back(qty(what + "_cure_time_min", "Cure time", m.profile->cure_time_min, "min"));
      st.text.push_back(fmt::format("Leave {} standing as poured, undisturbed, for {}{}.", standing,
                                    minutes(m.profile->cure_time_min), tail));
    } else {
      st.text.push_back(
          fmt::format("Leave {} standing as poured, undisturbed, for the cure time of the {}'s data sheet.",
                      standing, what));
      st.warnings.push_back("Cure time not known (see the warning at the top).");
    }
    s_.steps.push_back(std::move(st));
    return {};
  }

  // A material's pot life, cure time and profile in the sheet's JSON (null when not known).
  static void add_times(json& out, const Material& m) {
    out["pot_life_min"] = m.profile ? json(m.profile->pot_life_min) : json(nullptr);
    out["cure_time_min"] = m.profile ? json(m.profile->cure_time_min) : json(nullptr);
    if (m.profile) {
      out["profile"] = m.source;
      out["material_profile"] = core::to_json(*m.profile);
    }
  }

  static json pour_json(const Pour& pour, int vents, int pockets) {
    return {{"direction", vec_json(pour.direction)},
            {"tilt_deg", pour.tilt_deg},
            {"tilt_axis", vec_json(pour.tilt_axis)},
            {"tilted_up", vec_json(pour.tilted_up())},
            {"pour_point_mm", vec_json(pour.pour_point_mm)},
            {"vents", vents},
            {"air_pockets_without_vent", pockets}};
  }

  core::Result<void> cast_demold_step() {
    Step st;
    st.id = "cast_demold";
    st.title = "Demold the cast";
    st.text.push_back(fmt::format(
        "Open the clamps. Lift shell 1 off along the lift axis {}, then shell 2 the opposite way; they come "
        "straight off.",
        vec_text(d_.lift_axis)));
    st.text.push_back(
        "Peel silicone piece 1 off the cast, starting at the parting line where the two pieces meet, then "
        "piece 2. The silicone pieces and shells can be used again.");
    st.text.push_back("Cut the sprue and vents off the cast and sand the stubs flush.");
    st.quantities.push_back(qty("cast_volume_ml", "The cast", d_.model_volume_ml, "mL"));
    auto pic = picture(pictures_.cast_demold());
    if (!pic) return tl::unexpected(pic.error());
    st.pictures.push_back(*pic);
    s_.steps.push_back(std::move(st));
    return {};
  }

  const SheetData& d_;
  PictureMaker& pictures_;
  bool have_gcode_;
  Sheet s_;
};

std::string base64(std::string_view bytes) {
  static constexpr char kAlphabet[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const auto n = (std::uint32_t(std::uint8_t(bytes[i])) << 16) |
                   (std::uint32_t(std::uint8_t(bytes[i + 1])) << 8) | std::uint8_t(bytes[i + 2]);
    out += kAlphabet[n >> 18];
    out += kAlphabet[(n >> 12) & 63];
    out += kAlphabet[(n >> 6) & 63];
    out += kAlphabet[n & 63];
  }
  if (i < bytes.size()) {
    const bool two = i + 1 < bytes.size();
    const auto n = (std::uint32_t(std::uint8_t(bytes[i])) << 16) |
                   (two ? std::uint32_t(std::uint8_t(bytes[i + 1])) << 8 : 0);
    out += kAlphabet[n >> 18];
    out += kAlphabet[(n >> 12) & 63];
    out += two ? kAlphabet[(n >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

std::string escape_md(std::string_view s) {
  std::string out;
  for (char c : s) {
    if (c == '|' || c == '*' || c == '_' || c == '`' || c == '[' || c == ']' || c == '<' || c == '>')
      out += '\\';
    out += c;
  }
  return out;
}

json to_json(const Sheet& s) {
  json j = s.data;
  j["title"] = s.title;
  j["warnings"] = s.warnings;
  json pics = json::array();
  for (const auto& p : s.pictures)
    pics.push_back({{"file", p.file}, {"alt", p.alt}, {"width", p.width}, {"height", p.height}});
  j["pictures"] = pics;
  json steps = json::array();
  for (std::size_t i = 0; i < s.steps.size(); ++i) {
    const Step& st = s.steps[i];
    json q = json::array();
    for (const auto& x : st.quantities)
      q.push_back(
          {{"key", x.key}, {"label", x.label}, {"value", x.value}, {"unit", x.unit}, {"text", x.text}});
    json p = json::array();
    for (auto k : st.pictures) p.push_back(s.pictures[k].file);
    json step{{"number", i + 1}, {"id", st.id},   {"title", st.title},      {"text", st.text},
              {"quantities", q}, {"pictures", p}, {"warnings", st.warnings}};
    if (st.table) step["table"] = {{"columns", st.table->columns}, {"rows", st.table->rows}};
    steps.push_back(std::move(step));
  }
  j["steps"] = steps;
  return j;
}

std::string to_markdown(const Sheet& s) {
  std::string md = "# " + escape_md(s.title) + "\n\n";
  if (!s.warnings.empty()) {
    md += "> **Warnings**\n>\n";
    for (const auto& w : s.warnings) md += fmt::format("> - {}\n", escape_md(w));
    md += "\n";
  }
  if (s.overview < s.pictures.size())
    md += fmt::format("![{}]({})\n\n", escape_md(s.pictures[s.overview].alt), s.pictures[s.overview].file);
  for (std::size_t i = 0; i < s.steps.size(); ++i) {
    const Step& st = s.steps[i];
    md += fmt::format("## {}. {}\n\n", i + 1, escape_md(st.title));
    for (const auto& w : st.warnings) md += fmt::format("> **Warning:** {}\n\n", escape_md(w));
    for (const auto& t : st.text) md += fmt::format("{}\n\n", escape_md(t));
    if (st.table) {
      md += "|";
      for (const auto& c : st.table->columns) md += fmt::format(" {} |", escape_md(c));
      md += "\n|";
      for (std::size_t c = 0; c < st.table->columns.size(); ++c) md += "---|";
      md += "\n";
      for (const auto& r : st.table->rows) {
        md += "|";
        for (const auto& c : r) md += fmt::format(" {} |", escape_md(c));
        md += "\n";
      }
      md += "\n";
    }
    if (!st.quantities.empty()) {
      md += "| Quantity | Amount |\n|---|---|\n";
      for (const auto& q : st.quantities)
        md += fmt::format("| {} | {} |\n", escape_md(q.label), escape_md(q.text));
      md += "\n";
    }
    for (auto k : st.pictures)
      md += fmt::format("![{}]({})\n\n*{}*\n\n", escape_md(s.pictures[k].alt), s.pictures[k].file,
                        escape_md(s.pictures[k].alt));
  }
  md +=
      "Arrows and dots: red, pour here; orange, \"up\" while the mold leans by the tilt angle (grey: "
      "upright); green, the way a part moves; blue dots, vents; magenta dots, air pockets the tilt drains; "
      "yellow dots, slits.\n";
  return md;
}

constexpr std::string_view kCss = R"css(
body { font-family: "DejaVu Sans", Arial, sans-serif; color: #222; max-width: 190mm; margin: 1em auto;
       padding: 0 1em; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.3em; }
h2 { font-size: 1.25em; border-bottom: 2px solid #888; padding-bottom: 0.15em; margin-top: 1.6em; }
h2 .n { display: inline-block; min-width: 1.6em; height: 1.6em; line-height: 1.6em; text-align: center;
        border-radius: 50%; background: #333; color: #fff; margin-right: 0.4em; font-size: 0.9em; }
.warnings { border: 3px solid #c00; background: #fee; padding: 0.6em 1em; margin: 1em 0; }
.warnings h2 { border: none; color: #c00; margin: 0 0 0.3em 0; }
.warn { border-left: 5px solid #c00; background: #fee; padding: 0.3em 0.7em; margin: 0.5em 0; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.55em; text-align: left; vertical-align: top; }
th { background: #eee; }
td.v { text-align: right; white-space: nowrap; font-weight: bold; }
figure { margin: 0.8em 0; text-align: center; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; }
.legend { font-size: 0.85em; color: #555; margin-top: 2em; }
.key { display: inline-block; width: 0.9em; height: 0.9em; border-radius: 50%; vertical-align: middle;
       border: 1px solid #555; }
@media print {
  @page { size: A4; margin: 14mm; }
  body { max-width: none; margin: 0; padding: 0; font-size: 10.5pt; }
  section.step { break-before: page; page-break-before: always; }
  figure, table, .warn { break-inside: avoid; page-break-inside: avoid; }
  figure img { max-height: 150mm; width: auto; }
}
)css";

std::string key_span(const core::Rgb& c) {
  return fmt::format("<span class=\"key\" style=\"background:rgb({},{},{})\"></span>", c[0], c[1], c[2]);
}

std::string to_html(const Sheet& s) {
  std::string h;
  h += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
  h += "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n";
  h += "<title>" + html_escape(s.title) + "</title>\n<style>" + std::string(kCss) +
       "</style>\n</head>\n<body>\n";
  h += "<h1>" + html_escape(s.title) + "</h1>\n";
  auto figure = [&](const Picture& p) {
    return fmt::format(
        "<figure><img src=\"data:image/png;base64,{}\" width=\"{}\" height=\"{}\" "
        "alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
        base64(p.png), p.width, p.height, html_escape(p.alt), html_escape(p.alt));
  };
  if (!s.warnings.empty()) {
    h += "<div class=\"warnings\"><h2>Warnings</h2><ul>\n";
    for (const auto& w : s.warnings) h += "<li>" + html_escape(w) + "</li>\n";
    h += "</ul></div>\n";
  }
  if (s.overview < s.pictures.size()) h += figure(s.pictures[s.overview]);
  h += "<p>Steps:</p><ol>\n";
  for (const auto& st : s.steps)
    h += "<li><a href=\"#" + st.id + "\">" + html_escape(st.title) + "</a></li>\n";
  h += "</ol>\n";
  for (std::size_t i = 0; i < s.steps.size(); ++i) {
    const Step& st = s.steps[i];
    h += fmt::format("<section class=\"step\" id=\"{}\">\n<h2><span class=\"n\">{}</span>{}</h2>\n", st.id,
                     i + 1, html_escape(st.title));
    for (const auto& w : st.warnings) h += "<div class=\"warn\">" + html_escape(w) + "</div>\n";
    for (const auto& t : st.text) h += "<p>" + html_escape(t) + "</p>\n";
    if (st.table) {
      h += "<table><tr>";
      for (const auto& c : st.table->columns) h += "<th>" + html_escape(c) + "</th>";
      h += "</tr>\n";
      for (const auto& r : st.table->rows) {
        h += "<tr>";
        for (const auto& c : r) h += "<td>" + html_escape(c) + "</td>";
        h += "</tr>\n";
      }
      h += "</table>\n";
    }
    if (!st.quantities.empty()) {
      h += "<table class=\"q\">\n";
      for (const auto& q : st.quantities)
        h += fmt::format("<tr><td>{}</td><td class=\"v\" data-key=\"{}\" data-value=\"{}\">{}</td></tr>\n",
                         html_escape(q.label), q.key, q.value, html_escape(q.text));
      h += "</table>\n";
    }
    for (auto k : st.pictures) h += figure(s.pictures[k]);
    h += "</section>\n";
  }
  h += "<p class=\"legend\">Arrows and dots: " + key_span(kPourColour) + " red arrow, pour here; " +
       key_span(kTiltColour) +
       " orange arrow, \"up\" while the mold leans by the tilt angle (grey: upright); " +
       key_span(kMoveColour) + " green arrow, the way a part moves; " + key_span(kVentColour) + " vents; " +
       key_span(kTrapColour) + " air pockets the tilt drains; " + key_span(kSlitColour) + " slits.</p>\n";
  h += "</body>\n</html>\n";
  return h;
}

}  // namespace

core::Result<void> check_params(const CastingSheetParams& p) {
  if (p.picture_width < 200 || p.picture_width > 4000)
    return core::fail(core::ErrorCode::InvalidArgument,
                      fmt::format("picture_width must be 200 to 4000 pixels, got {}", p.picture_width));
  return {};
}

core::Result<CastingSheetFiles> write_casting_sheet(const std::filesystem::path& plan_dir,
                                                    const std::filesystem::path& gcode_dir,
                                                    const std::filesystem::path& out_dir,
                                                    const CastingSheetParams& params) {
  const auto start = std::chrono::steady_clock::now();
  if (auto c = check_params(params); !c) return tl::unexpected(c.error());
  auto data = read_plan(plan_dir);
  if (!data) return tl::unexpected(data.error());
  if (!gcode_dir.empty())
    if (auto r = attach_gcode(*data, gcode_dir); !r) return tl::unexpected(r.error());
  if (auto r = attach_materials(*data, params.silicone_profile, params.resin_profile); !r)
    return tl::unexpected(r.error());
  if (auto c = core::check_output_folder(out_dir); !c) return tl::unexpected(c.error());

  PictureMaker pictures(*data, params.picture_width);
  auto sheet = SheetBuilder(*data, pictures, !gcode_dir.empty()).build();
  if (!sheet) return tl::unexpected(sheet.error());
  double render_s = pictures.read_s();
  for (const auto& p : sheet->pictures) render_s += p.render_s;

  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec)
    return core::fail(core::ErrorCode::Io,
                      fmt::format("{}: cannot create the folder: {}", out_dir.string(), ec.message()));
  CastingSheetFiles files;
  for (const auto& p : sheet->pictures) {
    const auto path = out_dir / p.file;
    if (auto w = core::write_file_atomic(path, p.png); !w) return tl::unexpected(w.error());
    files.pictures.push_back(path);
  }
  files.html = out_dir / "casting_sheet.html";
  files.markdown = out_dir / "casting_sheet.md";
  files.json = out_dir / "casting_sheet.json";
  json j = to_json(*sheet);
  j["plan"] = plan_dir.string();
  j["gcode"] = gcode_dir.empty() ? json(nullptr) : json(gcode_dir.string());
  j["model"] = data->model_file.string();
  if (auto w = core::write_file_atomic(files.markdown, to_markdown(*sheet)); !w)
    return tl::unexpected(w.error());
  if (auto w = core::write_file_atomic(files.json, j.dump(2) + "\n"); !w) return tl::unexpected(w.error());
  if (auto w = core::write_file_atomic(files.html, to_html(*sheet)); !w) return tl::unexpected(w.error());

  files.warnings = sheet->warnings;
  // Step warnings that point back at the top ones are not repeated.
  for (const auto& st : sheet->steps)
    for (const auto& w : st.warnings)
      if (w.find("(see the warning at the top)") == std::string::npos) files.warnings.push_back(w);
  files.steps = sheet->steps.size();
  files.render_s = render_s;
  files.total_s = seconds_since(start);
  return files;
}

std::string html_escape(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (const char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&#39;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

}  // namespace moldcell::fabrication
