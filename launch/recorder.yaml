# The project's logger (workcell_logger through workcell.cli.log) on a cell's bus, for a later look at
# the run (tools/workcell view LOG, replay, plot); the log carries its message types.
# workcell.cell.LockstepCell starts it before its cell when asked to record (record_dir, or
# $WORKCELL_RECORD_DIR), so a trial, a demo part or a test leaves its whole traffic in
# dir/<name>-YYYYmmdd-HHMMSS.lcmlog; it also runs beside any cell:
#
#   tools/workcell launch launch/recorder.yaml --lcm-url URL --set dir=/tmp/logs --set name=run
#
# Format: docs/launch.md.
description: workcell_logger recording every channel of the bus into a folder
variables:
  dir: ${WORKCELL_ROOT}/logs
  name: cell
processes:
  - name: recorder
    command: ${PYTHON}
    args: [-m, workcell.cli.log, "${name}", --dir, "${dir}", --lcm-url, "${LCM_URL}"]
    ready: {output: "logging"}
    stop_timeout: 10       # it closes the file on SIGINT
