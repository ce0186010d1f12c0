"""The one thing pyproject.toml cannot say: the config tree at the top level (conf/) is installed as the
package `dfgat.conf`, beside the code found under src/. Everything else is in pyproject.toml."""

from setuptools import find_namespace_packages, find_packages, setup

# conf/ and every folder in it (config groups are data folders; the experiments hold an __init__.py)
CONFIG_PACKAGES = ["dfgat.conf"] + [f"dfgat.conf.{name}" for name in find_namespace_packages("conf")]

setup(
    packages=find_packages("src") + CONFIG_PACKAGES,
    package_dir={"": "src", "dfgat.conf": "conf"},
)
