#pragma once
// An independent parse-back checker for the slicer's G-code (tests only).
//
// It re-reads a program the way Marlin will run it and checks the acceptance rules of the
// slicer. It shares no code with fabrication/ on purpose: a bug in the slicer's own G-code
// reader or estimate must not hide the same bug in its output. Only the standard library is
// used.
//
// What parse_gcode() understands
// - Moves: G0/G1 (X Y Z E), G2/G3 arcs (I J or R; split into chords of at most 0.2 mm and 5°).
// - Modes, as Marlin 2 has them: G90 makes X, Y, Z *and E* absolute, G91 makes them all
//   relative; M82/M83 then switch E alone (so `G90` after `M83` turns E absolute again, the
//   classic pitfall). G92 sets the named axes (no axis named: all four to 0). G20/G21 inches/mm.
//   G28 homes the named axes (none named: all) to 0.
// - N<line> prefixes and *<checksum> suffixes are skipped; `;` starts a comment.
// - Whole-line comment tags: `;LAYER_CHANGE`, `;LAYER:<n>`, `;Z:`, `;HEIGHT:`, `;TYPE:`,
//   `;WIDTH:`, `;TIME:`, `;Filament used: <m>m[, <m>m...]`, `;LAYER_COUNT:`,
//   `; filament used [mm] =`, `; filament used [cm3] =`, `; filament used [g] =`,
//   `; estimated printing time (normal mode) = [Nd ][Nh ][Nm ]Ns`.
// - M104/M109/M140/M190 (S, R), M73 (P, R), M486 (T, S, A).
//
// Layers. A layer opens at `;LAYER_CHANGE` or `;LAYER:<n>`. When both tags are written for
// the same layer (one right after the other, no move in between), they open one layer, not
// two. `;Z:` and the first `;HEIGHT:` after the opening tag belong to that layer. Everything
// before the first layer tag is the preamble (start G-code: homing, heating, purge lines).
//
// Definitions the rules use
// - An *extrusion segment* is a move whose XY displacement is > 0 and whose E advances (> 0).
//   An *extrusion run* is a maximal sequence of consecutive extrusion segments.
// - A *retraction* is a move that takes E back (< 0) while moving the nozzle at most
//   `max_wipe_xy_mm` in XY: an E-only move (possibly with Z, i.e. retract-and-lift) or a
//   short wipe. Any other move that takes E back is a violation ("negative E on an XY move"),
//   in relative mode (a negative E word) and in absolute mode (E below the previous E without a
//   G92 in between) alike.
// - The *body* is everything from the first layer tag to the end of the file (the end G-code
//   included: its moves must stay inside the build volume too). The preamble is not
//   bounds-checked, because start G-code purges outside the print area on purpose (Prusa's
//   `G1 Y-3.0`); its extrusions still count in the net filament and for the heating rules.
// - *Net E* is the sum of every E change over the whole file (retractions subtract, purge
//   lines of the start G-code add): what the printer feeds. The body's net E is kept too,
//   because PrusaSlicer's "filament used" leaves the start G-code out
//   (GcodeCheckParams::filament_includes_preamble chooses).

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace moldcell::test {

struct GcodeCheckParams {
  /// Build volume, mm: every body move must stay in [0, bed_x] × [0, bed_y] × [0, max_z].
  double bed_x_mm = 200;
  double bed_y_mm = 200;
  double max_z_mm = 200;
  /// Layer height, mm: layer n (n >= 1) lies exactly this much above layer n - 1 (±1e-6).
  double layer_height_mm = 0.2;
  /// Height of layer 0, mm (±1e-6).
  double first_layer_height_mm = 0.2;
  /// Header and footer filament must match the net E within this fraction (plus half a unit
  /// of the last printed digit, so a rounded value is not a violation); default 0.5 %.
  double filament_tolerance_rel = 0.005;
  /// Longest allowed line in bytes, excluding the line break (`\n` or `\r\n`); Marlin's
  /// MAX_CMD_SIZE is 96.
  std::size_t max_line_bytes = 96;
  /// Hot-end target below which extrusion is a violation, °C (Marlin EXTRUDE_MINTEMP).
  double min_extrude_temp_c = 170;
  /// What the header and footer filament is compared with: the net E of the whole file (true;
  /// what the printer feeds, start G-code purge included) or of the body only (false;
  /// PrusaSlicer 2.5 reports the print without the custom start G-code).
  bool filament_includes_preamble = true;
  /// Longest XY move that may take E back (a wipe), mm; longer ones are violations. Our slicer
  /// does not wipe; PrusaSlicer's wipes run up to ~3.5 mm.
  double max_wipe_xy_mm = 1.0;
  /// Header `;TIME:`, `;Filament used:`, `;LAYER_COUNT:` and footer `; filament used [mm]`,
  /// `[g]` and `; estimated printing time (normal mode)` must be present (true), or are
  /// checked only where present (false; for snippets that do not carry them).
  bool require_metadata = true;
};

/// One extrusion move as it lies on the bed (arcs are split into chords).
struct Segment {
  double x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  /// Nozzle height at the end of the move, mm; NaN while Z has not been set (no G28/G92/G1 Z).
  double z = 0;
  /// Filament fed over the move, mm (> 0).
  double e_mm = 0;
  /// Last `;WIDTH:` value before the move, mm; 0 when none was seen.
  double width_mm = 0;
  /// Index into ParsedGcode::roles of the last `;TYPE:`; -1 before any.
  int role = -1;
  /// Object id of the last `M486 S<id>`; -1 outside any object.
  int object = -1;
  /// 1-based line number.
  std::size_t line = 0;
};

struct ParsedLayer {
  /// Values of the layer's `;Z:` and first `;HEIGHT:` tags, mm; nullopt when absent.
  std::optional<double> z_tag_mm;
  std::optional<double> height_tag_mm;
  /// `;LAYER:<n>` value; nullopt when absent.
  std::optional<long> index_tag;
  /// Line of the tag that opened the layer (1-based).
  std::size_t line = 0;
  std::vector<Segment> segments;
};

/// A number read from a header or footer comment.
struct TagValue {
  double value = 0;
  /// One unit of the last printed digit, in the tag's unit (0.01 for "12.34").
  double ulp = 1;
  std::size_t line = 0;
};

struct TemperatureCommand {
  std::size_t line = 0;
  /// 104, 109, 140 or 190.
  int code = 0;
  /// Target, °C: the S word, else the R word; nullopt when neither was given.
  std::optional<double> target_c;
  /// Hot-end commands only: moves that advanced E between this command and the next hot-end
  /// command, and the first of them (0 = none).
  std::size_t extrusions_until_next = 0;
  std::size_t first_extrusion_line = 0;
};

struct ProgressCommand {
  std::size_t line = 0;
  /// M73 P (percent) and R (minutes remaining); nullopt when absent.
  std::optional<double> percent;
  std::optional<double> remaining_min;
};

struct ObjectLabelCommand {
  std::size_t line = 0;
  /// The word letter: 'T' (object count), 'S' (start object, -1 = none), 'A' (name), ...
  char letter = 0;
  /// Number for T/S/P/U words, 0 for A.
  double number = 0;
  /// Text after the letter (the name for A).
  std::string text;
};

/// A move that took E back while moving in XY (see "retraction" above).
struct NegativeEMove {
  std::size_t line = 0;
  /// XY distance travelled, mm, and E change, mm (< 0).
  double xy_mm = 0;
  double e_mm = 0;
  /// The previous move was an extrusion segment (the move interrupts an extrusion run).
  bool in_run = false;
  /// E mode at the move: relative (M83/G91) or absolute.
  bool relative_e = true;
};

/// Extreme coordinate reached by a body move, with the line where it was first reached.
struct AxisExtreme {
  double value = 0;
  std::size_t line = 0;
};

struct ParsedGcode {
  std::vector<ParsedLayer> layers;
  /// Extrusion segments before the first layer tag (purge lines).
  std::vector<Segment> preamble_segments;
  /// Role names in order of first appearance (`;TYPE:` values).
  std::vector<std::string> roles;

  /// Net E over the whole file, and over the body only, mm.
  double net_e_mm = 0;
  double body_net_e_mm = 0;
  /// Moves that took E back without XY travel (E-only retractions, possibly with a Z lift).
  std::size_t retractions = 0;
  /// Moves that took E back while moving in XY (wipes, or violations: check_gcode decides with
  /// max_wipe_xy_mm).
  std::vector<NegativeEMove> negative_e_moves;

  /// Header values.
  std::optional<TagValue> time_s;
  std::optional<TagValue> filament_used_m;
  std::optional<TagValue> layer_count_tag;
  /// Footer values.
  std::optional<TagValue> filament_used_mm;
  std::optional<TagValue> filament_used_cm3;
  std::optional<TagValue> filament_used_g;
  std::optional<TagValue> estimated_time_s;

  /// Highest Z reached by any move with known Z (whole file), mm; 0 when none.
  double max_z_mm = 0;
  /// Bounds of body move end points (and arc chord points), mm: X and Y of moves that change X
  /// or Y, Z of moves that change Z; nullopt for an axis no body move changed.
  std::optional<AxisExtreme> body_min_x, body_max_x, body_min_y, body_max_y, body_min_z, body_max_z;

  std::vector<TemperatureCommand> temperatures;
  /// First move that advanced E (1-based line); 0 when there is none.
  std::size_t first_extrusion_line = 0;
  std::vector<ObjectLabelCommand> object_labels;
  std::vector<ProgressCommand> progress;

  /// Number of lines, and the length of every line in bytes without the line break
  /// (index = line - 1).
  std::size_t line_count = 0;
  std::vector<std::uint32_t> line_bytes;

  /// Role name of a segment ("" when it has none).
  std::string_view role_name(const Segment& s) const {
    return s.role >= 0 && static_cast<std::size_t>(s.role) < roles.size() ? std::string_view(roles[s.role])
                                                                          : std::string_view();
  }
};

/// Reads a program. Never fails: what it cannot read (a malformed number) it skips, as the
/// firmware would ignore the word.
ParsedGcode parse_gcode(std::string_view text);

/// Every violated rule as one sentence naming the line (empty = all good). At most 10
/// sentences per rule; an 11th says how many more there were. Rules:
/// - E: no negative-E move with XY travel > max_wipe_xy_mm (both E modes).
/// - Bounds: body moves inside [0, bed_x] × [0, bed_y] × [0, max_z] (1e-6 mm slack): a move
///   that changes X or Y must end inside in X and Y, one that changes Z inside in Z (so the
///   first `G1 Z` of layer 0 may start where the purge line left the nozzle).
/// - Layers: at least one; `;Z:` of layer 0 = first_layer_height, each next exactly
///   +layer_height (±1e-6), so strictly increasing; `;HEIGHT:` (if present) = that step;
///   every extrusion segment of the layer at that Z (z-hop travel is not extrusion, so it is
///   ignored); a layer with neither `;Z:` nor extrusions has no Z (violation); `;LAYER:<n>`
///   indices consecutive.
/// - Heating: before the first extrusion, a hot-end target >= min_extrude_temp set (M104/M109)
///   and waited for (M109), and a bed command (M140/M190, any value: some materials print on a
///   cold bed); no extrusion after a hot-end command with a target below min_extrude_temp.
/// - Metadata: `;Filament used:` (m) and `; filament used [mm]` equal the net E (whole file or
///   body, see filament_includes_preamble) within filament_tolerance_rel; `;LAYER_COUNT:` equals the number
///   of layers; `; filament used [g]` present and > 0 when filament was used; `;TIME:` equals the footer
///   estimate within 1 s. With require_metadata each of these must be present.
/// - Lines: none longer than max_line_bytes.
/// - Progress: M73 P within 0..100 and non-decreasing, M73 R non-increasing and >= 0.
std::vector<std::string> check_gcode(const ParsedGcode& gcode, const GcodeCheckParams& params);

/// Number of layers (layer tags, both-tags-at-once counted once).
inline std::size_t layer_count(const ParsedGcode& gcode) {
  return gcode.layers.size();
}
/// Net filament over the whole file, mm.
inline double net_filament_mm(const ParsedGcode& gcode) {
  return gcode.net_e_mm;
}

}  // namespace moldcell::test
