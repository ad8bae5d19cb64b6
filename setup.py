"""Package discovery for setuptools (the metadata is in pyproject.toml).

The card's three top-level folders install as one import package: ``gbe_filters/`` (the core) and,
mapped into it, ``drivers/`` as ``gbe_filters.drivers`` (telemetry in) and ``replay/`` as
``gbe_filters.replay`` (log replay, streaming, CLI). Every package below them is *found* (any folder
with an ``__init__.py``), never listed by hand: a new sub-package cannot be left out of the wheel.
"""

from setuptools import find_packages, setup

MAPPED = {"gbe_filters.drivers": "drivers", "gbe_filters.replay": "replay"}


def packages() -> list[str]:
    """The core's packages plus every package under the mapped folders, under their installed names."""
    found = find_packages(include=["gbe_filters", "gbe_filters.*"])
    for name, folder in MAPPED.items():
        found += [name] + [f"{name}.{sub}" for sub in find_packages(folder)]
    return sorted(found)


setup(packages=packages(), package_dir=MAPPED)
