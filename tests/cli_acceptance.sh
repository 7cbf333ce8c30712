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

# The subcommands this build has (a narrower MOLDCELL_MODULES leaves some out): cases of the
# others are skipped.
built=" $("$moldcell" --help | awk '/^Subcommands:/ { on = 1; next } on && NF { print $1 }' | tr '\n' ' ') "
left_out() {
  case "$1" in
    inspect | repair | plan | render | slice | print | sim | discover | workcell) [[ "$built" != *" $1 "* ]] ;;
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

for c in inspect repair plan render slice print sim discover workcell "workcell run" "workcell status" \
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

echo "$cases cases, $failures failed, $skipped skipped (subcommands not in this build)"
[ "$failures" -eq 0 ]
