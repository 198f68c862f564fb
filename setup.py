"""The configs travel inside the package: a wheel carries ``conf/``, the job files of
``jobs/`` and the data card template as ``womd_tools/conf``, ``womd_tools/job_files`` and
``womd_tools/card_template`` (``womd_tools/configs.py`` finds them there when no checkout
lies beside the package). Everything else is in ``pyproject.toml``.

The one compiled module, the Scenario wire reader, is optional: where it cannot be built (no
C compiler), the install goes on and decoding takes the protobuf API path, slower, with the
same results."""

from pathlib import Path

from setuptools import Extension, find_packages, setup

# Each config group is a resource package of its own, so that setuptools packages it as
# one (a folder of package data inside another package reads to it as a package left out).
GROUPS = sorted(
    p.name for p in Path(__file__).resolve().parent.joinpath("conf").iterdir() if p.is_dir()
)
RESOURCES = {
    "womd_tools.conf": ("conf", ["*.yaml"]),
    **{f"womd_tools.conf.{group}": (f"conf/{group}", ["*.yaml"]) for group in GROUPS},
    "womd_tools.job_files": ("jobs", ["*.yaml"]),
    "womd_tools.card_template": ("data_cards", ["template.md"]),
}

setup(
    packages=[*find_packages(include=["womd_tools*", "cpbp*"]), *RESOURCES],
    package_dir={package: folder for package, (folder, _) in RESOURCES.items()},
    package_data={package: files for package, (_, files) in RESOURCES.items()},
    ext_modules=[
        Extension(
            "womd_tools.scenario._scenario_wire",
            ["womd_tools/scenario/_scenario_wire.c"],
            extra_compile_args=["-O2", "-std=c11"],
            optional=True,
        )
    ],
)
