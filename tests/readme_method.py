"""The README's add-a-method example, saved as a file and imported as a plug-in would be."""

from __future__ import annotations

import contextlib
import importlib.util
import re
from collections.abc import Iterator
from pathlib import Path

from zsrl_bench.agents import registry

README = Path(__file__).resolve().parents[1] / "README.md"
_BLOCK = re.compile(r"```python\n# algorithms/(\w+)\.py\n(.*?)```", re.S)


def readme_method() -> tuple[str, str, str]:
    """(file stem, registered name, code) of the README's example method, registered under a
    name of its own (``<name>_readme_copy``): a reader who saved the example where its header
    says has registered ``<name>`` already, and both are held to the contract."""
    found = _BLOCK.search(README.read_text())
    assert found, "README lost its add-a-method example (a ```python block headed # algorithms/…)"
    name = re.search(r'@register\("(\w+)"', found.group(2))
    assert name, "the README example registers no method"
    copy = f"{name.group(1)}_readme_copy"
    code = found.group(2).replace(f'@register("{name.group(1)}"', f'@register("{copy}"', 1)
    return found.group(1), copy, code


@contextlib.contextmanager
def registered_readme_method(folder: Path) -> Iterator[str]:
    """Save the example as ``<folder>/<stem>.py``, import that file (it registers itself), yield
    its name, and take it out of the registry again afterwards."""
    stem, name, code = readme_method()
    path = folder / f"{stem}.py"
    path.write_text(code)
    spec = importlib.util.spec_from_file_location(f"readme_example_{stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    registry.names()  # the shipped plug-ins first, as the harness loads them
    spec.loader.exec_module(module)
    try:
        yield name
    finally:
        registry._REGISTRY.pop(name, None)
