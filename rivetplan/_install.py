"""Is the `app`, `planner` and `dynamics` that Python finds rivetplan's own?

rivetplan's distribution installs three top-level packages whose names are common (PyPI has a
`planner` distribution, for one). Installed side by side, the other distribution's files
overwrite ours or shadow them, and the failure shows up far from its cause. `check_packages`
looks, without importing them, at where each package is found and whether it holds the
modules only rivetplan's has; a stranger is a `ForeignPackageError` naming the path. It also
warns when another installed distribution declares one of the three names.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import warnings
from pathlib import Path

# a module only rivetplan's package of that name has
SIGNATURES = {"app": "store.py", "planner": "export.py", "dynamics": "vibration_map.py"}
DISTRIBUTION = "rivetplan"


class ForeignPackageError(ImportError):
    """A top-level package that rivetplan needs is another distribution's."""


class ForeignDistributionWarning(UserWarning):
    """Another installed distribution declares one of rivetplan's top-level packages."""


def package_dir(name: str) -> Path | None:
    """Where `import name` would load package `name` from (None: not found, or no package)."""
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations))).resolve()


def check_packages(names=tuple(SIGNATURES)) -> dict[str, Path]:
    """{name: directory} of rivetplan's top-level packages; ForeignPackageError where the
    package found is not rivetplan's (another distribution's files, or a folder on sys.path
    that shadows ours), ForeignDistributionWarning where another distribution declares it."""
    found = {}
    for name in names:
        where = package_dir(name)
        if where is None or not (where / SIGNATURES[name]).is_file():
            raise ForeignPackageError(
                f"the package {name!r} that Python finds ({where or 'none'}) is not "
                f"rivetplan's (no {SIGNATURES[name]}): another distribution installed a "
                f"top-level {name!r} over or before it. Uninstall that distribution (pip "
                f"show -f <name>), or install rivetplan in a virtual environment of its own.",
                name=name, path=str(where) if where else None)
        found[name] = where
    try:
        owners = importlib.metadata.packages_distributions()
    except Exception:  # broken metadata of some other distribution: nothing to say
        owners = {}
    for name in names:
        others = sorted({d for d in owners.get(name, [])
                         if d.lower().replace("_", "-") != DISTRIBUTION})
        if others:
            warnings.warn(f"the distribution(s) {others} also install a top-level {name!r} "
                          f"package; its files may overwrite rivetplan's {found[name]}",
                          ForeignDistributionWarning, stacklevel=3)
    return found
