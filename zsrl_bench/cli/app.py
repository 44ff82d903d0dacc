"""The ``zsrl`` command: ``zsrl <command> [-m] [--cfg job] [--help] key=value ...``.

Every command's options compose with Hydra (:mod:`zsrl_bench.cli.compose`, schemas in
:mod:`zsrl_bench.cli.schemas`); ``zsrl train -m`` sweeps run through the launcher
(:mod:`zsrl_bench.cli.sweep`).
"""

from __future__ import annotations

import errno
import sys
from typing import Any

from zsrl_bench.cli.schemas import COMMANDS, Command
from zsrl_bench.core import signals
from zsrl_bench.core.errors import RunFailed, UserError
from zsrl_bench.core.offscreen_gl import check_mujoco_gl
from zsrl_bench.launch.cell import EXIT_LOCKED
from zsrl_bench.records.lock import RunLocked

FLAGS = {"-m": "multirun", "--multirun": "multirun", "--cfg": "cfg", "-c": "cfg",
         "-h": "help", "--help": "help"}


def _usage() -> str:
    lines = ["usage: zsrl <command> [-m] [--cfg job] [key=value ...]", "", "commands:"]
    lines += [f"  {name:<16s} {cmd.help}" for name, cmd in COMMANDS.items()]
    lines += ["", "Options use Hydra's override grammar: key=value, +key=value, ~key, "
              "++key=value,", "lists [a,b], ${interpolation}; -m sweeps (zsrl train -m "
              "seed=0,1,2).", "`zsrl <command> --help` lists a command's options; "
              "`zsrl --shell-completion install=bash` completes them."]
    return "\n".join(lines)


def _split_flags(name: str, rest: list[str]) -> tuple[dict[str, Any], list[str]]:
    """The ``-m``, ``--cfg job`` and ``--help`` flags, and the overrides."""
    flags: dict[str, Any] = {"multirun": False, "cfg": None, "help": False}
    overrides: list[str] = []
    args = iter(rest)
    for arg in args:
        flag = FLAGS.get(arg.split("=", 1)[0]) if arg.startswith("-") else None
        if flag is None:
            if arg.startswith("-") and "=" not in arg:
                raise UserError(f"unknown flag {arg!r}; known: {', '.join(FLAGS)}")
            overrides.append(arg)
        elif flag == "cfg":
            value = arg.split("=", 1)[1] if "=" in arg else next(args, None)
            if value != "job":
                raise UserError(f"--cfg {value or ''}: only `--cfg job` (the composed config "
                                f"of zsrl {name}) is known")
            flags["cfg"] = value
        else:
            flags[flag] = True
    return flags, overrides


def _run_command(name: str, cmd: Command, flags: dict[str, Any], overrides: list[str]) -> int:
    from zsrl_bench.cli.compose import compose

    if cmd.schema is None:
        if overrides:
            raise UserError(f"zsrl {name} takes no options (got {overrides[0]!r})")
        cmd.run(None)
        return 0
    if flags["multirun"]:
        if name != "train":
            raise UserError("-m (a sweep) is for zsrl train; zsrl grid runs a grid file")
        from zsrl_bench.cli.sweep import run_sweep, show_sweep

        (show_sweep if flags["cfg"] else run_sweep)(overrides, _say)
        return 0
    composed = compose(cmd.schema, overrides, full_layer=bool(flags["cfg"]))
    if flags["cfg"]:
        from zsrl_bench.cli.schemas import show_config

        print(show_config(name, composed), end="")
        return 0
    cmd.run(composed.config)
    return 0


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# OSErrors that a path the user gave causes, and what to do (others, e.g. a full disk: exit 1)
PATH_ERRORS = {
    errno.EROFS: "the file system is read-only; choose a writable folder",
    errno.EACCES: "no permission; choose a folder you can write to or fix its permissions",
    errno.EPERM: "no permission; choose a folder you can write to or fix its permissions",
    errno.ENOTDIR: "a part of the path is a file, not a folder; fix the path",
    errno.EISDIR: "it is a folder where a file is expected; fix the path",
    errno.ELOOP: "the path runs in a loop of symbolic links; fix the links or the path",
    errno.ENAMETOOLONG: "the path is too long; choose a shorter one",
    errno.ENOSPC: "the disk is full; free space or choose another folder and rerun the same "
                  "command",
}


def _after_interrupt(name: str) -> str:
    """What an interrupted command leaves and how to go on."""
    if name == "download":
        return "rerun the same command to resume (a download continues from its partial file)"
    if name == "collect":
        return "rerun the same command to resume (a collection keeps its saved episodes)"
    if name in ("train", "grid"):
        return "rerun the same command to resume (a run continues from its last checkpoint)"
    return "nothing half-written was kept; rerun the same command to start it again"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if args[0] in ("-sc", "--shell-completion"):
        from zsrl_bench.cli.completion import shell_completion

        return shell_completion(args[1:], list(COMMANDS))
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"zsrl: unknown command {name!r}; known: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    cmd = COMMANDS[name]
    try:
        if cmd.schema is not None:  # a bare first word: zsrl download exorl ...
            from zsrl_bench.cli.compose import positional_args

            rest = positional_args(cmd.schema, rest)
        flags, overrides = _split_flags(name, rest)
        if flags["help"]:
            from zsrl_bench.cli.help import command_help

            print(command_help(name, cmd.help))
            return 0
        check_mujoco_gl()  # before any simulator import reads it
        with signals.handling():  # SIGTERM (Slurm's preemption) stops as Ctrl-C does
            return _run_command(name, cmd, flags, overrides)
    except BrokenPipeError:  # e.g. `zsrl grid dry_run=true | head`
        sys.stderr.close()
        return 0
    except RunLocked as err:
        print(f"zsrl {name}: {err}", file=sys.stderr)
        return EXIT_LOCKED
    except UserError as err:
        print(f"zsrl {name}: error: {err}", file=sys.stderr)
        return 2
    except RunFailed as err:
        print(f"zsrl {name}: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:
        what = getattr(err, "message", "") or _after_interrupt(name)
        signame = f" ({err.name})" if isinstance(err, signals.Interrupted) else ""
        print(f"zsrl {name}: interrupted{signame}; {what}", file=sys.stderr)
        return err.exit_code if isinstance(err, signals.Interrupted) else 130
    except OSError as err:  # e.g. a full disk while collecting: say which file, not a traceback
        where = f" ({err.filename})" if err.filename else ""
        if err.errno in PATH_ERRORS:  # the path given is unusable: bad input
            print(f"zsrl {name}: error: {err.strerror or err}{where}: {PATH_ERRORS[err.errno]}",
                  file=sys.stderr)
            return 2
        print(f"zsrl {name}: error: {err.strerror or err}{where}; free space or fix the path and "
              f"rerun the same command", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
