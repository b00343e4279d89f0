"""workcell.launch: launch files (`spec`: read and checked, nothing started on a mistake) and the
supervisor that runs them (`supervisor.Launch`: start, poll, stop). docs/launch.md."""
from .spec import LaunchFileError, LaunchSpec, ProcessSpec, Readiness, load_launch
from .supervisor import (EXIT_FAILED, EXIT_OK, EXIT_STARTUP, EXIT_TIMEOUT, EXIT_USAGE, End, Event, Launch,
                         LaunchError, describe_exit, shell_exit_code)

__all__ = ["LaunchFileError", "LaunchSpec", "ProcessSpec", "Readiness", "load_launch", "EXIT_FAILED", "EXIT_OK",
           "EXIT_STARTUP", "EXIT_TIMEOUT", "EXIT_USAGE", "End", "Event", "Launch", "LaunchError", "describe_exit",
           "shell_exit_code"]
