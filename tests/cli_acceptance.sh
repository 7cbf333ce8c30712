#!/bin/bash
# The command line's contract (README "Exit codes"), for every subcommand: --help succeeds with
# nothing on stderr; a missing file, a folder, a FIFO (which must never be opened: a reader would
# block) and a config of the wrong type are each refused with exactly one line on stderr naming
# the path, and exit 2. Usage errors (bad option values, an unknown command) are one line, exit 2.
#
#   cli_acceptance.sh MOLDCELL SOURCE_DIR MODELS_DIR
set -u
moldcell=$1
src=$2
models=$3
work=$(mktemp -d "${TMPDIR:-/tmp}/moldcell_cli_acceptance.XXXXXX")
trap 'rm -rf "$work"' EXIT
failures=0
cases=0

mkfifo "$work/fifo"
mkdir "$work/folder"
model="$models/procedural/torus.stl"
gcode="$src/examples/gcode/ring.gcode"
printf '{"name": 5}\n' >"$work/printer_type.json"
printf '{"kind": "filament", "name": 5}\n' >"$work/material_type.json"
printf '{"directions": 5}\n' >"$work/planner_type.json"
printf '{"fill_internal_voids": "yes"}\n' >"$work/repair_type.json"
printf '{"layer_height_mm": "thin"}\n' >"$work/slicer_type.json"
printf '{"boards": 5}\n' >"$work/boards_type.json"
printf '{"name": 5, "printers": [{"name": "a", "port": "/dev/null"}], "jobs": []}\n' >"$work/cell_type.json"
printf '{"printers": [{"name": "a", "port": "/dev/null"}], "jobs": [], "journal": "folder"}\n' \
  >"$work/cell_journal.json"
# Plan folders for `sheet`: plan.json a FIFO; plan.json with the mold stage's lift axis a string.
mkdir "$work/plan_fifo" "$work/plan_type"
mkfifo "$work/plan_fifo/plan.json"
printf '{"model": "m.stl", "mold": {"lift_axis": "up"}}\n' >"$work/plan_type/plan.json"
printf 'not a folder\n' >"$work/file.txt"

# The subcommands this build has (a narrower MOLDCELL_MODULES leaves some out): cases of the
# others are skipped.
built=" $("$moldcell" --help | awk '/^Subcommands:/ { on = 1; next } on && NF { print $1 }' | tr '\n' ' ') "
left_out() {
  case "$1" in
    inspect | repair | plan | sheet | render | slice | print | sim | discover | workcell)
      [[ "$built" != *" $1 "* ]]
      ;;
    *) return 1 ;;
  esac
}
skipped=0
if left_out inspect; then
  echo "FAIL: no subcommands found in moldcell --help"
  exit 1
fi

# expect CODE NEEDLE ARGS...: exit CODE, exactly one line on stderr containing NEEDLE.
expect() {
  local code=$1 needle=$2
  shift 2
  if left_out "${1:-}"; then
    skipped=$((skipped + 1))
    return
  fi
  cases=$((cases + 1))
  local err="$work/stderr" rc
  timeout 60 "$moldcell" "$@" >/dev/null 2>"$err" </dev/null
  rc=$?
  local lines
  lines=$(wc -l <"$err")
  if [ "$rc" -ne "$code" ] || [ "$lines" -ne 1 ] || ! grep -qF -- "$needle" "$err"; then
    failures=$((failures + 1))
    echo "FAIL: moldcell $*"
    echo "  expected exit $code and one line containing '$needle'; got exit $rc, $lines lines:"
    sed 's/^/    /' "$err"
  fi
}

# help ARGS...: --help exits 0, prints on stdout, nothing on stderr.
help() {
  if left_out "${1:-}"; then
    skipped=$((skipped + 1))
    return
  fi
  cases=$((cases + 1))
  local out="$work/stdout" err="$work/stderr" rc
  timeout 60 "$moldcell" "$@" --help >"$out" 2>"$err" </dev/null
  rc=$?
  if [ "$rc" -ne 0 ] || [ -s "$err" ] || [ ! -s "$out" ]; then
    failures=$((failures + 1))
    echo "FAIL: moldcell $* --help: exit $rc, stderr:"
    sed 's/^/    /' "$err"
  fi
}

# bad_inputs CMD... -- REST...: CMD PATH REST for a missing file, a folder, a FIFO.
bad_inputs() {
  local -a before=() after=()
  while [ "$1" != "--" ]; do
    before+=("$1")
    shift
  done
  shift
  after=("$@")
  expect 2 "$work/missing.stl" "${before[@]}" "$work/missing.stl" "${after[@]}"
  expect 2 "$work/folder" "${before[@]}" "$work/folder" "${after[@]}"
  expect 2 "$work/fifo" "${before[@]}" "$work/fifo" "${after[@]}"
}

for c in inspect repair plan sheet render slice print sim discover workcell "workcell run" "workcell status" \
  "workcell cancel" "workcell sim"; do
  # shellcheck disable=SC2086
  help $c
done
help

# Inputs.
bad_inputs inspect --
bad_inputs repair -- "$work/out.stl"
bad_inputs plan -- -o "$work/plan"
bad_inputs render -- -o "$work/out.png"
bad_inputs slice -- -o "$work/out.gcode"
bad_inputs print -- --sim
bad_inputs workcell run --
bad_inputs workcell status --
bad_inputs workcell cancel -- some_job
bad_inputs workcell sim -- a
# Configs given as a missing file, a folder, a FIFO.
bad_inputs repair "$model" "$work/out.stl" --config --
bad_inputs plan "$model" -o "$work/plan" --config --
bad_inputs plan "$model" -o "$work/plan" --printer --
bad_inputs plan "$model" -o "$work/plan" --silicone --
bad_inputs slice "$model" -o "$work/out.gcode" --printer --
bad_inputs slice "$model" -o "$work/out.gcode" --material --
bad_inputs slice "$model" -o "$work/out.gcode" --config --
bad_inputs print "$gcode" --sim --profile --
bad_inputs sim --printer --
bad_inputs discover --boards --
# Configs of the wrong type: the file, the key and what was expected, in one line.
expect 2 "\"fill_internal_voids\" must be true or false" repair "$model" "$work/out.stl" \
  --config "$work/repair_type.json"
expect 2 "\"directions\" must be an object" plan "$model" -o "$work/plan" --config "$work/planner_type.json"
expect 2 "\"name\" must be a string" plan "$model" -o "$work/plan" --printer "$work/printer_type.json"
expect 2 "\"name\" must be a string" slice "$model" -o "$work/out.gcode" --printer "$work/printer_type.json"
expect 2 "\"name\" must be a string" slice "$model" -o "$work/out.gcode" --material "$work/material_type.json"
expect 2 "\"layer_height_mm\" must be a number" slice "$model" -o "$work/out.gcode" \
  --config "$work/slicer_type.json"
expect 2 "\"name\" must be a string" print "$gcode" --sim --profile "$work/printer_type.json"
expect 2 "\"name\" must be a string" sim --printer "$work/printer_type.json"
expect 2 "$work/boards_type.json" discover --boards "$work/boards_type.json"
expect 2 "\"name\" must be a string" workcell run "$work/cell_type.json"
expect 2 "\"name\" must be a string" workcell cancel "$work/cell_type.json" some_job
expect 2 "\"journal\"" workcell run "$work/cell_journal.json"
# Outputs refused before any work.
expect 2 "$work/folder" repair "$model" "$work/folder"
expect 2 "$work/nope/out.stl" repair "$model" "$work/nope/out.stl"
expect 2 "$work/out.xyz" repair "$model" "$work/out.xyz"
expect 2 "$work/folder" render "$model" -o "$work/folder"
expect 2 "$work/folder" slice "$model" -o "$work/folder"
expect 2 "$work/fifo" plan "$model" -o "$work/fifo"
expect 2 "$work/nope/x.txt" print "$gcode" --sim --transcript "$work/nope/x.txt"
# The casting sheet: the plan folder missing, a file, without plan.json, plan.json a FIFO (never
# opened) or of the wrong type; the output folder a file; the G-code folder and the material
# overrides missing, a folder or a FIFO.
expect 2 "$work/missing_plan" sheet "$work/missing_plan" -o "$work/sheet"
expect 2 "$work/file.txt" sheet "$work/file.txt" -o "$work/sheet"
expect 2 "$work/folder/plan.json" sheet "$work/folder" -o "$work/sheet"
expect 2 "$work/plan_fifo/plan.json" sheet "$work/plan_fifo" -o "$work/sheet"
expect 2 "mold.lift_axis must be three numbers" sheet "$work/plan_type" -o "$work/sheet"
expect 2 "$work/file.txt" sheet "$work/plan_type" -o "$work/file.txt"
expect 2 "$work/missing" sheet "$work/plan_type" --gcode "$work/missing" -o "$work/sheet"
expect 2 "$work/fifo" sheet "$work/plan_type" --gcode "$work/fifo" -o "$work/sheet"
bad_inputs sheet "$work/plan_type" -o "$work/sheet" --silicone --
bad_inputs sheet "$work/plan_type" -o "$work/sheet" --resin --
expect 2 "--width" sheet "$work/plan_type" -o "$work/sheet" --width 10
[ -e "$work/sheet" ] && {
  failures=$((failures + 1))
  echo "FAIL: a refused moldcell sheet created its output folder"
}
# Usage errors.
expect 2 "unknown command 'bogus'" bogus
expect 2 "command is required"
expect 2 "--baud" print "$gcode" --sim --baud 0
expect 2 "--baud" print "$gcode" --sim --baud -5
expect 2 "--comm-timeout" print "$gcode" --sim --comm-timeout -1
expect 2 "--comm-timeout" print "$gcode" --sim --comm-timeout nan
expect 2 "--first-line" print "$gcode" --sim --first-line -1
expect 2 "$work/folder" print "$gcode" --port "$work/folder"
expect 2 "tcp://localhost:notaport" print "$gcode" --port tcp://localhost:notaport
expect 2 "tcp://localhost:0" print "$gcode" --port tcp://localhost:0
expect 2 "--time-scale" sim --time-scale nan
expect 2 "--wait" workcell cancel "$src/configs/workcell/two_sims.json" ring --wait nan

# A real plan (the torus, coarse, with the shipped polyurethane: not a built-in resin, so only
# plan.json can give its figures) and its sheet: success with nothing on stderr and no "data
# sheet" warning; the materials in plan.json of the wrong type, an override of the wrong type and
# one of another material are each one line, exit 2.
if left_out plan || left_out sheet; then
  skipped=$((skipped + 1))
else
  cases=$((cases + 1))
  printf '%s\n' '{"analysis": {"target_edge_rel": 0.04}, "volume": {"lattice_edge_factor": 4},' \
    '"directions": {"direction_samples": 48, "visibility_samples": 2000}, "compare_unweighted": false,' \
    '"solids": {"voxel_mm": 1.0}}' >"$work/coarse.json"
  if ! timeout 300 "$moldcell" plan "$model" --config "$work/coarse.json" -o "$work/plan" \
    --resin "$src/configs/materials/polyurethane_resin.json" >"$work/plan.out" 2>"$work/plan.err" \
    </dev/null; then
    failures=$((failures + 1))
    echo "FAIL: moldcell plan of the torus for the sheet cases:"
    sed 's/^/    /' "$work/plan.err"
  else
    cases=$((cases + 1))
    timeout 300 "$moldcell" sheet "$work/plan" -o "$work/sheet" >"$work/sheet.out" 2>"$work/sheet.err" \
      </dev/null
    rc=$?
    if [ "$rc" -ne 0 ] || [ -s "$work/sheet.err" ] || grep -qF "data sheet" "$work/sheet.out" ||
      ! grep -qF "casting_sheet.html (14 steps" "$work/sheet.out" ||
      [ ! -s "$work/sheet/casting_sheet.html" ] || [ ! -s "$work/sheet/casting_sheet.json" ] ||
      [ ! -s "$work/sheet/casting_sheet.md" ]; then
      failures=$((failures + 1))
      echo "FAIL: moldcell sheet $work/plan -o $work/sheet: exit $rc, stdout and stderr:"
      sed 's/^/    /' "$work/sheet.out" "$work/sheet.err"
    fi
    mkdir "$work/plan_materials"
    sed 's/"degas": true/"degas": "yes"/' "$work/plan/plan.json" >"$work/plan_materials/plan.json"
    expect 2 "\"degas\" must be true or false" sheet "$work/plan_materials" -o "$work/sheet_x"
    expect 2 "\"name\" must be a string" sheet "$work/plan" -o "$work/sheet_x" \
      --silicone "$work/material_type.json"
    expect 2 "but the plan was made for" sheet "$work/plan" -o "$work/sheet_x" \
      --resin "$src/configs/materials/epoxy_resin.json"
  fi
fi

echo "$cases cases, $failures failed, $skipped skipped (subcommands not in this build)"
[ "$failures" -eq 0 ]
