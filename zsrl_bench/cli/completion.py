"""Shell completion of ``zsrl``: command names, then each command's options through Hydra's
completion logic (config keys, the ``algorithm`` group's options, file paths).

``eval "$(zsrl --shell-completion install=bash)"`` installs it for bash (zsh: run
``autoload -U bashcompinit && bashcompinit`` first); the shell calls
``zsrl --shell-completion query=bash`` with the line in ``$COMP_LINE``.
"""

from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path

BASH_SCRIPT = """_zsrl_complete() {
    local choices
    choices=$(COMP_LINE="$COMP_LINE" COMP_POINT="$COMP_POINT" {zsrl} --shell-completion \
query=bash 2>/dev/null)
    COMPREPLY=($(compgen -o nospace -W "$choices" -- "${COMP_WORDS[COMP_CWORD]}"))
}
COMP_WORDBREAKS=${COMP_WORDBREAKS//=}
complete -o nospace -o default -F _zsrl_complete zsrl
"""


def completions(line: str, commands: list[str]) -> list[str]:
    """Completions of the last word of ``line`` (a whole ``zsrl ...`` command line)."""
    from zsrl_bench.cli.compose import complete, positional_args
    from zsrl_bench.cli.schemas import SCHEMAS

    words = line.split()[1:]  # without `zsrl`
    typing_first = not words or (len(words) == 1 and not line.endswith(" "))
    if typing_first:
        prefix = words[0] if words else ""
        return [c for c in commands if c.startswith(prefix)]
    if words[0] not in SCHEMAS:
        return []
    rest = line.split(None, 2)[2] if len(line.split(None, 2)) > 2 else ""
    schema = SCHEMAS[words[0]]
    head, _, tail = rest.partition(" ")
    if tail or rest.endswith(" "):  # a finished bare first word (zsrl download exorl ...)
        rest = " ".join([*positional_args(schema, [head]), tail])
    return complete(schema, rest)


def _executable() -> list[str]:
    """The ``zsrl`` that installs the completion, by absolute path, so that the script works
    when it runs as ``.venv/bin/zsrl`` with no ``zsrl`` on the PATH; ``python -m
    zsrl_bench.cli`` names this interpreter and module."""
    program = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if program is not None and program.name == "zsrl" and program.exists():
        return [str(program.resolve())]
    return [sys.executable, "-m", "zsrl_bench.cli"]


def shell_completion(args: list[str], commands: list[str]) -> int:
    """``zsrl --shell-completion install=bash | uninstall=bash | query=bash``."""
    arg = args[0] if args else ""
    if arg == "install=bash":
        command = " ".join(shlex.quote(word) for word in _executable())
        print(BASH_SCRIPT.replace("{zsrl}", command), end="")
    elif arg == "uninstall=bash":
        print("complete -r zsrl")
    elif arg == "query=bash":
        print(" ".join(completions(os.environ.get("COMP_LINE", "zsrl "), commands)))
    else:
        print(f"zsrl: --shell-completion {arg!r}: use install=bash, uninstall=bash or query=bash "
              f"(zsh: autoload -U bashcompinit && bashcompinit, then install=bash)",
              file=sys.stderr)
        return 2
    return 0
