"""docs/architecture.md is generated from the code (scripts/gen_architecture.py) and must stay what it generates."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def gen():
    return _generator()


@pytest.fixture(scope="module")
def page(gen) -> str:
    return gen.render()


def _generator():
    spec = importlib.util.spec_from_file_location("gen_architecture", ROOT / "scripts" / "gen_architecture.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_committed_page_is_what_the_code_generates(page):
    assert (ROOT / "docs" / "architecture.md").read_text() == page, \
        "docs/architecture.md is stale: run python scripts/gen_architecture.py"


def test_the_page_shows_real_signatures_and_the_backbone_has_no_cycle(gen, page):
    text = page
    # a signature as the code has it, a dataclass's fields, a first docstring line
    assert "* `build_backbone(cfg: BackboneConfig | dict, *, device: str | torch.device | None=None) -> VLABackbone`" in text
    assert "`policy_batching: str = 'per_sample'`" in text
    assert "### `vla_lie_head/cli/finetune.py`" in text
    mods = gen.collect()
    graph = gen.import_graph(mods, by_part=False)
    assert "vla_lie_head.backbone.checkpoint" in graph["vla_lie_head.backbone.build"]
    assert "vla_lie_head.backbone.build" not in graph.get("vla_lie_head.backbone.checkpoint", set())
    assert not any("vla_lie_head.backbone.build" in c for c in gen.cycles(graph))


def test_check_mode_reports_a_stale_page(gen, tmp_path, monkeypatch, capsys):
    stale = tmp_path / "architecture.md"
    stale.write_text("# old\n")
    monkeypatch.setattr(gen, "OUT", stale)
    assert gen.main(["--check"]) == 1 and "out of date" in capsys.readouterr().err
    assert gen.main([]) == 0 and gen.main(["--check"]) == 0
