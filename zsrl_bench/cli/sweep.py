"""``zsrl train -m ...``: a Hydra sweep expanded into grid cells and run by the project's launcher.

Hydra's sweep syntax (``algorithm=fb,vcfb seed=range(0,3) algorithm=glob(*fb)``) gives one
override list per job; each job composes to one :class:`TrainConfig` and so to one grid cell,
run as ``zsrl grid`` runs its cells: local workers or submitit, finished cells skipped,
unfinished ones resumed, one lock per run, ``dry_run=true`` printing the commands. A sweep of
methods x domains x datasets x seeds can be saved as a grid file (``save_grid=path.yaml``) for
``zsrl status`` and ``zsrl report``.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import re
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from zsrl_bench.cli.compose import Sweep, compose, expand_sweep
from zsrl_bench.cli.schemas import SCHEMAS, SWEEP_FIELDS, TrainCommand, train_config
from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.core.config import ConfigError, to_dict
from zsrl_bench.launch.grid import (
    GRID_DIR,
    GRID_OWNED,
    Cell,
    CellRule,
    GridSpec,
    cells,
    check_grid_name,
    load_grid,
)
from zsrl_bench.launch.launcher import (
    check_cell_options,
    check_launch_options,
    dry_run_interrupts,
    launch_cells,
    memory_note,
)
from zsrl_bench.records.runs import PROTOCOL_VERSION
from zsrl_bench.training.config import LOCATION_FIELDS, TrainConfig, default_run_dir

# keys the default run directory names: sweeping them needs no extra folder level
IDENTITY_KEYS = frozenset({"algorithm", "domain", "dataset", "seed", "subsample", "source"})
PRESENTATION_KEYS = frozenset({"progress"})


def _key(swept_key: str) -> str:
    return swept_key.lstrip("+~")


def sweep_commands(args: list[str]) -> tuple[Sweep, list[TrainCommand]]:
    """The expanded sweep and every job's composed ``zsrl train`` config."""
    sweep = expand(args)
    return sweep, compose_jobs(sweep)


def expand(args: list[str]) -> Sweep:
    """The sweep's jobs; a launch option (``launcher=``, ``workers=``, ...) may not be swept."""
    sweep = expand_sweep(SCHEMAS["train"], args)
    launch_swept = sorted(k for k in map(_key, sweep.swept) if k.split(".")[0] in SWEEP_FIELDS)
    if launch_swept:
        raise ConfigError(f"{launch_swept[0]} is how the sweep runs, not a swept option: give it "
                          f"one value")
    return sweep


# what the `agent` layer is computed from (cli/schemas.py, _agent_layer: the method's defaults
# for its algorithm, domain, dataset, regime and preset): a value of these composes anew
LAYER_INPUTS = frozenset({"algorithm", "domain", "dataset", "subsample", "preset"})


def compose_jobs(sweep: Sweep, first: TrainCommand | None = None) -> list[TrainCommand]:
    """Every job's composed config, as ``compose`` gives it, in job order.

    A full Hydra composition takes about 0.1 s, so a 10,000-cell sweep would take minutes: jobs
    that differ only in plain swept fields (``seed``, ``steps``, ... but not the method's layer
    or what it is computed from) share one composition, and each takes its own typed values of
    those fields. A job whose value does not type (``seed=x``) composes on its own, so that its
    error reads as ``zsrl train``'s. ``first``: the first job's composition, when made already.
    """
    schema = SCHEMAS["train"]
    fast = _fast_keys(sweep)
    typer = _FieldTyper()
    bases: dict[tuple[str, ...], TrainCommand] = {}
    out = []
    for index, job in enumerate(sweep.jobs):
        shared = tuple(o for o in job if o.split("=", 1)[0] not in fast)
        own = {o.split("=", 1)[0]: o for o in job if o.split("=", 1)[0] in fast}
        values = {key: typer.value(override) for key, override in own.items()}
        if shared not in bases or any(v is _UNTYPED for v in values.values()):
            cmd = first if index == 0 and first is not None else compose(schema, job).config
            bases.setdefault(shared, cmd)
            out.append(cmd)
            continue
        out.append(_with_values(bases[shared], values))
    return out


def _fast_keys(sweep: Sweep) -> frozenset[str]:
    """Swept keys a job can set on a composition of another: plain top-level fields (no ``+``,
    ``~`` or dots, no config group, not the layer or its inputs, not a dict or dataclass
    field), and no interpolation anywhere (``agent.z_dim='${seed}'`` follows the seed)."""
    schema = SCHEMAS["train"]
    if any("${" in o for o in sweep.jobs[0]) or any(
            "${" in v for values in sweep.swept.values() for v in values):
        return frozenset()
    plain = {f.name for f in dataclasses.fields(schema.config_cls)
             if f.name not in _CONTAINER_FIELDS}
    excluded = LAYER_INPUTS | set(schema.groups) | set(schema.layer_keys)
    roots = [_key(o.split("=", 1)[0]).split(".")[0] for o in sweep.jobs[0]]
    # ``seed=0,1 ++seed=5``: the later override wins, which only a composition knows
    return frozenset(k for k in sweep.swept
                     if k in plain and k not in excluded and roots.count(k) == 1)


def _merges(value: Any) -> bool:
    """A dict or a dataclass: an override merges into it key by key."""
    return isinstance(value, dict) or dataclasses.is_dataclass(value)


def _mutable(value: Any) -> bool:
    """A value two jobs must not share (each composition makes its own)."""
    return isinstance(value, list) or _merges(value)


_DEFAULTS = {f.name: getattr(TrainCommand(), f.name) for f in dataclasses.fields(TrainCommand)}
# fields that merge key by key: a value does not simply replace another
_CONTAINER_FIELDS = frozenset(name for name, value in _DEFAULTS.items() if _merges(value))
_MUTABLE_FIELDS = tuple(name for name, value in _DEFAULTS.items() if _mutable(value))
_UNTYPED = object()  # a value that does not type: the job composes on its own


class _FieldTyper:
    """A swept field's value as a composition types it: Hydra's parse of the override, set on
    the structured config as Hydra sets an override (``OmegaConf.update``), read back."""

    def __init__(self) -> None:
        self.parser = OverridesParser.create()
        self.node = OmegaConf.structured(TrainCommand)
        self.cache: dict[str, Any] = {}

    def value(self, override: str) -> Any:
        if override not in self.cache:
            self.cache[override] = self._typed(override)
        return self.cache[override]

    def _typed(self, override: str) -> Any:
        try:
            parsed = self.parser.parse_override(override)
            key = parsed.key_or_group
            OmegaConf.update(self.node, key, parsed.value(), merge=True)
            value = self.node[key]
        except Exception:  # noqa: BLE001 - composing it alone says what is wrong
            return _UNTYPED
        return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) \
            else value


def _with_values(base: TrainCommand, values: dict[str, Any]) -> TrainCommand:
    """``base`` with ``values`` set; its lists, dicts and dataclasses are copied, as each
    composition makes its own, so that no two jobs share one."""
    copies = {name: getattr(base, name) for name in _MUTABLE_FIELDS}
    copies.update(values)  # a typed list value is cached: one per distinct override
    return dataclasses.replace(base, **{k: copy.deepcopy(v) if _mutable(v) else v
                                        for k, v in copies.items()})


def variant_name(swept: dict[str, list[str]], job: list[str]) -> str:
    """The folder naming a job's values of swept keys that the run directory does not name
    (e.g. ``agent.lr=0.0001``), as Hydra's ``override_dirname``; "" when there are none."""
    extra = [_key(k) for k in swept if _key(k) not in IDENTITY_KEYS | LOCATION_FIELDS]
    chosen = {_key(o.split("=", 1)[0]): o.split("=", 1)[1] for o in job if "=" in o}
    parts = [f"{k}={chosen[k]}" for k in extra if k in chosen]
    return re.sub(r"[^\w.=,+\-]", "_", ",".join(parts))


def sweep_cells(sweep: Sweep, commands: list[TrainCommand]) -> list[Cell]:
    """One cell per job; a job whose swept values the run path does not name gets its own
    folder level (``.../<algorithm>/<key=value>/seed_<seed>``) unless it sets ``run_dir``."""
    out, seen = [], {}
    for job, cmd in zip(sweep.jobs, commands, strict=True):
        cfg = train_config(cmd)
        variant = variant_name(sweep.swept, job)
        if variant and not cfg.run_dir:
            default = default_run_dir(cfg)
            cfg = dataclasses.replace(cfg, run_dir=str(default.parent / variant / default.name))
        cell = Cell(cfg.algorithm, cfg.domain, cfg.dataset, cfg.seed, cfg)
        folder = os.path.abspath(cell.run_dir)  # x, ./x and y/../x are one folder
        if folder in seen:
            raise ConfigError(f"jobs {seen[folder]!r} and {' '.join(job)!r} would share the "
                              f"run directory {folder}; sweep run_dir too, or drop one")
        seen[folder] = " ".join(job)
        out.append(cell)
    return out


def _unique(values: list[Any]) -> list[Any]:
    return list(dict.fromkeys(values))


_MISSING = object()  # an agent option a cell does not override


def _flat_options(cfg: TrainConfig) -> dict[str, Any]:
    """A cell's options as a grid would set them: TrainConfig fields (grid-owned and
    presentation ones left out) and ``agent.<key>`` per method override."""
    data = to_dict(cfg)
    agent = data.pop("agent")
    out = {k: v for k, v in data.items() if k not in GRID_OWNED and k not in PRESENTATION_KEYS}
    out.update({f"agent.{k}": v for k, v in agent.items()})
    return out


def _mode(values: list[Any]) -> Any:
    reprs = [repr(v) for v in values]
    return values[max(range(len(values)), key=lambda i: (reprs.count(reprs[i]), -i))]


def _function_of(cells_: list[Cell], values: list[Any], attrs: tuple[str, ...]
                 ) -> dict[tuple[str, ...], Any] | None:
    """{(cell attrs): value} when ``values`` is a function of those cell attributes, else None."""
    table: dict[tuple[str, ...], Any] = {}
    for cell, value in zip(cells_, values, strict=True):
        group = tuple(getattr(cell, a) for a in attrs)
        if group in table and repr(table[group]) != repr(value):
            return None
        table[group] = value
    return table


def _put(block: dict[str, Any], key: str, value: Any) -> None:
    if key.startswith("agent."):
        block.setdefault("agent", {})[key.split(".", 1)[1]] = value
    else:
        block[key] = value


def factor_options(cells_: list[Cell]) -> tuple[dict[str, Any], dict[str, dict[str, Any]],
                                                dict[str, dict[str, Any]], list[CellRule]]:
    """(train, domain_train, method_train, cell_train) that give every cell its options: each
    option goes to the coarsest block it is a function of (every cell, its domain, its method,
    its method and domain); one that varies with dataset or seed raises a one-line error."""
    default = to_dict(TrainConfig())
    flats = [_flat_options(c.config) for c in cells_]
    keys = list(dict.fromkeys(k for f in flats for k in f))
    train: dict[str, Any] = {}
    by_domain: dict[str, dict[str, Any]] = {}
    by_method: dict[str, dict[str, Any]] = {}
    rules: dict[Any, dict[str, Any]] = {}
    for key in keys:
        values = [f.get(key, _MISSING) for f in flats]
        # agent options are overrides of each method's own defaults: absent means "the default"
        plain = _MISSING if key.startswith("agent.") else default[key]
        for attrs, target in ((("domain",), by_domain), (("method",), by_method),
                              (("method", "domain"), rules)):
            table = _function_of(cells_, values, attrs)
            if table is None:
                continue
            found = list(table.values())
            common = _MISSING if any(v is _MISSING for v in found) else _mode(found)
            if common is not _MISSING and repr(common) != repr(plain):
                _put(train, key, common)
            for group, value in table.items():
                if value is not _MISSING and repr(value) != repr(common):
                    block = target.setdefault(group if len(group) > 1 else group[0], {})
                    _put(block, key, value)
            break
        else:
            raise ConfigError(f"save_grid: option {key} varies with the dataset or seed, which a "
                              f"grid file cannot express (it sets options per method and per "
                              f"domain); sweep it in separate grids")
    cell_rules = [CellRule(methods=[m], domains=[d], train=t) for (m, d), t in rules.items()]
    return train, by_domain, by_method, cell_rules


def sweep_grid(name: str, sweep_cells_: list[Cell], slurm: Any) -> GridSpec:
    """The grid file of a sweep, or a one-line error when the sweep is not a grid (methods x
    domains x datasets x seeds, with options per method and per domain at most)."""
    configs = [c.config for c in sweep_cells_]
    for key in ("source", "subsample"):
        values = _unique([getattr(c, key) for c in configs])
        if len(values) > 1:
            raise ConfigError(f"save_grid: the sweep varies {key} ({values}); a grid file holds "
                              f"one {key}: save one sweep per value")
    if any(c.run_dir for c in configs):
        raise ConfigError("save_grid: the sweep is not methods x domains x datasets x seeds: "
                          "it gives runs their own folders (run_dir=, or an option swept on its "
                          "own); sweep only algorithm, domain, dataset and seed to save it")
    train, by_domain, by_method, rules = factor_options(sweep_cells_)
    spec = GridSpec(name=name, protocol=PROTOCOL_VERSION,
                    methods=_unique([c.algorithm for c in configs]),
                    domains=_unique([c.domain for c in configs]),
                    datasets=_unique([c.dataset for c in configs]),
                    seeds=_unique([c.seed for c in configs]), source=configs[0].source,
                    subsample=configs[0].subsample, train=train, domain_train=by_domain,
                    method_train=by_method, cell_train=rules, slurm=slurm)
    expected = sorted(repr(dataclasses.replace(c, progress=True)) for c in configs)
    rebuilt = sorted(repr(dataclasses.replace(c.config, progress=True)) for c in cells(spec))
    if rebuilt != expected:
        raise ConfigError("save_grid: the sweep is not methods x domains x datasets x seeds "
                          "(some combination is missing or repeated); sweep only algorithm, "
                          "domain, dataset and seed to save it as a grid")
    return spec


def grid_text(spec: GridSpec) -> str:
    """The YAML text of a sweep's grid file."""
    data = to_dict(spec)
    data.pop("collect")
    for key in ("domain_train", "method_train", "cell_train", "variants"):
        if not data[key]:
            data.pop(key)
    return "# saved from a `zsrl train -m` sweep\n" + OmegaConf.to_yaml(data)


def check_grid_target(path: Path, text: str, overwrite: bool) -> None:
    """save_grid= (a .yaml path, checked first) writes never a shipped grid or a folder, and a
    file that exists with other contents only with ``overwrite=true`` (the same contents: a
    rerun, nothing changes)."""
    if path.resolve().parent == GRID_DIR.resolve():
        raise ConfigError(f"save_grid={path}: that is a grid shipped with zsrl-bench; save the "
                          f"sweep under another path")
    if path.is_dir():
        raise ConfigError(f"save_grid={path}: is a folder; give a file path ending in .yaml")
    if path.exists() and not overwrite and _read(path) != text:
        raise ConfigError(f"save_grid={path}: the file exists with other contents; pass "
                          f"overwrite=true to replace it, or choose another path")


def _read(path: Path) -> str | None:
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError):
        return None


def save_grid(path: Path, text: str) -> None:
    """Write the grid file atomically (unless it holds ``text`` already), then read it back as
    ``zsrl grid`` would."""
    if _read(path) != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "w") as f:
            f.write(text)
    load_grid(str(path))


def run_sweep(args: list[str], say: Any) -> None:
    """``zsrl train -m ...``: expand, check every cell, then launch (or print with
    ``dry_run=true``)."""
    sweep = expand(args)
    first = compose(SCHEMAS["train"], sweep.jobs[0]).config  # dry_run= is one value for all
    if first.dry_run:
        with dry_run_interrupts():  # a stopped dry run has nothing to resume
            _run_sweep(sweep, first, say)
    else:
        _run_sweep(sweep, first, say)


def _run_sweep(sweep: Sweep, first: TrainCommand, say: Any) -> None:
    """Compose every job, check every cell as ``zsrl train`` would, then print or launch."""
    commands = compose_jobs(sweep, first)
    options = commands[0]
    check_launch_options(options)
    all_cells = sweep_cells(sweep, commands)
    check_cell_options(all_cells)  # every check of `zsrl train`, before anything runs
    name = Path(options.save_grid).stem if options.save_grid else "sweep"
    spec = GridSpec(name=name, slurm=options.slurm)
    if options.save_grid:
        spec = _grid_file(name, all_cells, options, say)
    if options.dry_run:
        for cell in all_cells:
            print(cell.command())
        if options.launcher == "local":
            say(memory_note(all_cells, options))
        return
    say(f"sweep: {len(all_cells)} cell(s)")
    hint = (f"`zsrl status grid={options.save_grid}` shows each error" if options.save_grid
            else "each cell's train.log (in its run directory) has the error")
    launch_cells(spec, all_cells, options, options.results_root, hint, say, kind="sweep")


def _grid_file(name: str, all_cells: list[Cell], options: TrainCommand, say: Any) -> GridSpec:
    """save_grid=: the sweep's grid, written (or, in a dry run, printed)."""
    path = Path(options.save_grid)
    if path.suffix not in (".yaml", ".yml"):
        raise ConfigError(f"save_grid={path}: give a path ending in .yaml")
    check_grid_name(name, f"save_grid={path}")  # the file's stem is its name: loadable later
    spec = sweep_grid(name, all_cells, options.slurm)
    text = grid_text(spec)
    check_grid_target(path, text, options.overwrite)
    if options.dry_run:
        print(f"# dry run: grid file {path} not written; it would hold:")
        print(text, end="")
    else:
        save_grid(path, text)
        say(f"grid file {path}: `zsrl status grid={path}` and `zsrl report grid={path}` read it")
    return spec


def show_sweep(args: list[str], say: Any) -> None:
    """``zsrl train -m ... --cfg job``: each job's composed config, without running."""
    from zsrl_bench.cli.compose import Composed
    from zsrl_bench.cli.schemas import show_config

    sweep, commands = sweep_commands(args)
    for index, (job, cmd) in enumerate(zip(sweep.jobs, commands, strict=True)):
        print(f"# job {index}: {' '.join(job)}")
        print(show_config("train", Composed(cmd, None)), end="")
