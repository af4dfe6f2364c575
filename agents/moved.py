"""Old module paths of ``agents`` (before its subpackages), kept importable for users' code.

Version 0.1 kept every module in one flat folder; the modules now live in subpackages by concern
(docs/design.md section 3). ``import agents.level_k`` and ``python -m agents.plots`` still work:
a finder on ``sys.meta_path`` (installed by ``agents/__init__.py``) answers an old path with the
module at its new path, the same module object, and warns once with a ``DeprecationWarning``
that names the new path.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings

#: Old module path -> new module path.
MOVED_MODULES = {
    "agents.tree_search": "agents.drivers.tree_search",
    "agents.branch_and_bound": "agents.drivers.branch_and_bound",
    "agents.level_k": "agents.drivers.level_k",
    "agents.adaptive": "agents.drivers.adaptive",
    "agents.runner": "agents.experiments.runner",
    "agents.parallel": "agents.experiments.parallel",
    "agents.records": "agents.experiments.records",
    "agents.recovery": "agents.experiments.recovery",
    "agents.tournament": "agents.experiments.tournament",
    "agents.video": "agents.media.video",
    "agents.plots": "agents.media.plots",
    "agents.sessions": "agents.media.sessions",
    "agents.keyboard": "agents.media.keyboard",
    "agents.explicit.dataset": "agents.distill.dataset",
    "agents.explicit.labels": "agents.distill.labels",
    "agents.explicit.train": "agents.distill.train",
    "agents.explicit.agreement": "agents.distill.agreement",
}


class _MovedModuleLoader(importlib.abc.Loader):
    """Loads an old path as the module at its new path (``python -m`` runs the new module's code)."""

    def __init__(self, new_name: str):
        self.new_name = new_name

    def create_module(self, spec):
        return importlib.import_module(self.new_name)

    def exec_module(self, module) -> None:
        """Nothing to run: the module at the new path is already imported."""

    def get_code(self, fullname: str):
        return importlib.util.find_spec(self.new_name).loader.get_code(self.new_name)


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths of :data:`MOVED_MODULES`."""

    def find_spec(self, fullname: str, path=None, target=None):
        new_name = MOVED_MODULES.get(fullname)
        if new_name is None:
            return None
        warnings.warn(
            f"{fullname} moved to {new_name}; import it from there (the old path will be removed)",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.machinery.ModuleSpec(fullname, _MovedModuleLoader(new_name))


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, MovedModuleFinder) for finder in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
