"""Exit codes of every delaylab command and process, and the rule that turns a run's metrics into one."""

from __future__ import annotations

EXIT_OK = 0  # the run's expectations hold (a command: it did what was asked)
EXIT_FAILED = 1  # an expectation failed, the run diverged, was unsafe or is partial, or a process failed
EXIT_BAD_INPUT = 2  # bad input; the message names the field and the allowed values
EXIT_INTERRUPTED = 130  # stopped by Ctrl-C (the shells' 128 + SIGINT); a sweep resumes when run again

HELP = ("exit codes: 0 the run's expectations hold, 1 an expectation failed, the run diverged, was unsafe "
        "(too long in safe mode) or is partial, 2 bad input")

BAD_INPUT = "bad input (the message names the field or option)"
INTERRUPTED = "interrupted (Ctrl-C)"
RUN_FAILED = "an expectation failed, the run diverged, was unsafe (too long in safe mode) or a plugin raised"

# What each command's exit codes mean: only the codes the command can return (its --help lists them).
COMMAND_EXITS = {
    "run": {EXIT_OK: "the run's expectations hold", EXIT_FAILED: RUN_FAILED, EXIT_BAD_INPUT: BAD_INPUT,
            EXIT_INTERRUPTED: INTERRUPTED},
    "up": {EXIT_OK: "the run's expectations hold", EXIT_FAILED: RUN_FAILED + ", or the run is partial (a process "
           "failed or was stopped)", EXIT_BAD_INPUT: BAD_INPUT, EXIT_INTERRUPTED: INTERRUPTED + ", partial run kept"},
    "sweep": {EXIT_OK: "every run is in results.csv (a diverged run is a result)", EXIT_BAD_INPUT: BAD_INPUT,
              EXIT_INTERRUPTED: INTERRUPTED + ": the same command again resumes"},
    "analyze": {EXIT_OK: "analysed", EXIT_BAD_INPUT: BAD_INPUT, EXIT_INTERRUPTED: INTERRUPTED},
    "chain": {EXIT_OK: "written", EXIT_BAD_INPUT: BAD_INPUT, EXIT_INTERRUPTED: INTERRUPTED},
    "report": {EXIT_OK: "written", EXIT_BAD_INPUT: BAD_INPUT, EXIT_INTERRUPTED: INTERRUPTED},
    "export": {EXIT_OK: "written", EXIT_BAD_INPUT: BAD_INPUT + ", or a missing extra (the message gives the pip "
               "command)", EXIT_INTERRUPTED: INTERRUPTED},
    "warm": {EXIT_OK: "compiled or loaded", EXIT_BAD_INPUT: BAD_INPUT, EXIT_INTERRUPTED: INTERRUPTED},
    "certs": {EXIT_OK: "written", EXIT_BAD_INPUT: BAD_INPUT + ", or no openssl command",
              EXIT_INTERRUPTED: INTERRUPTED},
    "benchmark": {EXIT_OK: "every run ran", EXIT_FAILED: "some runs raised (their cells say error)",
                  EXIT_BAD_INPUT: BAD_INPUT, EXIT_INTERRUPTED: INTERRUPTED},
}


def exits_help(command: str | None) -> str:
    """The epilog of ``command``'s --help (None: of ``delaylab`` itself, which lists every code)."""
    if command is None:
        return f"{HELP}, {EXIT_INTERRUPTED} {INTERRUPTED}; each command's --help lists its own"
    return "exit codes: " + ", ".join(f"{code} {meaning}" for code, meaning in COMMAND_EXITS[command].items())


def run_exit_code(metrics: dict) -> int:
    """0 for a complete run whose verdict is ok, else 1 (a partial run is never ok)."""
    return EXIT_OK if metrics["verdict"] == "ok" and not metrics.get("partial", False) else EXIT_FAILED
