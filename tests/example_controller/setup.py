"""Package metadata is declarative: see setup.cfg (the plugin is its [options.entry_points])."""
from setuptools import setup

setup()
