"""results/datasets/class_cards.py: this machine's d4rl files beside the committed cards, a cell per
card field, '=' where the two agree to the printed digits and 'here / committed' where they differ."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DS = "hopper-random-d4rl-v5"


@pytest.mark.slow
def test_class_cards_mark_what_agrees_and_show_both_values_where_it_differs(tmp_path, monkeypatch, capsys):
    from qdot.behaviour import make
    from qdot.data.digest import content_sha256
    from qdot.data.info import dataset_info
    from qdot.training.provenance import cpu_class

    monkeypatch.setenv("QDOT_DATA_DIR", str(tmp_path / "data"))
    small = make.make_dataset(DS, size=500)  # random actions: no policy call, seconds
    target = small.parent / f"{DS}.hdf5"  # where the registry looks for the full-size id
    small.rename(target)
    card = dataset_info(DS)["card"]
    committed = {DS: {"card": dict(card, return_mean=card["return_mean"] + 1.0, episodes=card["episodes"] + 2)},
                 "hopper-medium-d4rl-v5": {"card": card}}  # not made here: left out
    here = tmp_path / "cards"
    here.mkdir()
    (here / "d4rl_cards.json").write_text(json.dumps(committed))
    spec = importlib.util.spec_from_file_location("class_cards", ROOT / "results" / "datasets" / "class_cards.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "HERE", here)
    mod.main()
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"# d4rl datasets made on {cpu_class()} against the committed cards (x86_64-avx2)"
    rows = [ln for ln in out if ln.startswith("| hopper")]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[0] == DS and cells[1] == content_sha256(target)[:12] + "…"
    got = dict(zip(mod.KEYS, cells[2:]))
    assert got["rows"] == "=500"
    assert got["episodes"] == f"{card['episodes']:,} / {card['episodes'] + 2:,}"
    assert got["return_mean"] == f"{card['return_mean']:,.2f} / {card['return_mean'] + 1.0:,.2f}"
    assert got["return_min"] == f"={card['return_min']:,.2f}"
