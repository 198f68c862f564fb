"""The configs travel inside the package: a wheel carries ``conf/``, the job files of
``jobs/`` and the data card template as ``womd_tools/conf``, ``womd_tools/job_files`` and
``womd_tools/card_template`` (``womd_tools/configs.py`` finds them there when no checkout
lies beside the package). Everything else is in ``pyproject.toml``.

The one compiled module, the Scenario wire reader, is optional: where it cannot be built (no
C compiler), the install goes on and decoding takes the protobuf API path, slower, with the
same results."""

from setuptools import Extension, find_packages, setup

RESOURCES = {
    "womd_tools.conf": ("conf", ["*.yaml", "*/*.yaml"]),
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
