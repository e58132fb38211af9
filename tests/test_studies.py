"""Studies (studies/<name>/): each reruns from its README's command; here, on tiny hand-made records."""

import json

from studies.real_fold_repetitions.__main__ import compare, main


def detail(kinds: dict[str, str]) -> dict:
    """A real_nec_detail.json with one family whose verdict at each n_EC is `kinds[n_ec]`."""
    verdicts = {n: {"kind": kind, "p": 0.01, "n": 16} for n, kind in kinds.items()}
    return {"stitch": {"families": {"ec_curve/within_vs_pchip_reference": {"label": "EC curve vs cubic",
                                                                             "verdicts": verdicts}},
                       "beyond": {}}}


def test_fold_repetitions_count_agreements_undecided_differences_and_flips(tmp_path):
    lines, counts = compare(detail({"1": "better", "2": "undecided", "3": "better"}),
                            detail({"1": "better", "2": "worse", "3": "worse"}))
    assert counts == {"agree": 1, "one undecided": 1, "flip": 1}
    assert "| stitch | EC curve vs cubic | 3 | better (p = 0.01, 16 textiles) | worse (p = 0.01, 16 textiles) | flip |" in lines
    for name, kinds in (("a", {"1": "better"}), ("b", {"1": "undecided"})):
        (tmp_path / name).mkdir()
        (tmp_path / name / "real_nec_detail.json").write_text(json.dumps(detail(kinds)))
    out = tmp_path / "verdicts.md"
    assert main(["--first", str(tmp_path / "a"), "--second", str(tmp_path / "b"), "--out", str(out)]) == 0
    assert "0 agree, 1 differ with one side undecided" in out.read_text()
    assert main(["--first", str(tmp_path / "a"), "--second", str(tmp_path / "missing"), "--out", str(out)]) == 2
