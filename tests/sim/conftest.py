import tomllib
from importlib import resources

import pytest


def paper_dict():
    text = (resources.files("orbcal.scenario") / "builtin" / "paper.toml").read_bytes()
    return tomllib.loads(text.decode())


@pytest.fixture
def paper():
    return paper_dict()
