"""Map each source folder onto one subpackage of the `embodiswap` namespace.

`flows/` installs as `embodiswap.flows`, `tasks/` as `embodiswap.tasks`, and so on; nothing
installs a top-level `models` or `tasks` module. Subpackages are found, not listed, so a new
subfolder is never missing from the wheel.
"""

from setuptools import find_namespace_packages, setup

FOLDERS = ("flows", "tasks", "models", "robots", "storage")

packages = []
for folder in FOLDERS:
    packages += [f"embodiswap.{folder}"]
    packages += [f"embodiswap.{folder}.{sub}" for sub in find_namespace_packages(where=folder, exclude=["*__pycache__*"])]

setup(
    package_dir={f"embodiswap.{folder}": folder for folder in FOLDERS},
    packages=packages,
    include_package_data=True,
    package_data={"embodiswap.robots": ["assets/**/*"], "embodiswap.flows": ["web/**/*"],
                  "embodiswap.flows.dashboard": ["templates/*", "static/*"]},
)
