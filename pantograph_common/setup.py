"""Package metadata is declarative: see setup.cfg."""
from setuptools import setup

setup()
