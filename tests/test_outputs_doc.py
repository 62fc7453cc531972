"""docs/outputs.md: every command has a section, and the key check can fail."""

import json

from outputs_doc import documented, flatten, undocumented

from ladrc_jax.cli import build_parser

PAGE = """
## `ladrc-jax toy`

### `out.json`

| key under `runs.<name>` | unit | meaning |
| --- | --- | --- |
| `rms_m`, `runs[].t` | m | |

### `fig_<name>.png`

## Other section

| `ignored` | | |
"""


def test_every_command_has_a_section():
    sub = next(
        a
        for a in build_parser()._actions
        if hasattr(a, "choices") and a.choices and "demo" in a.choices
    )
    assert set(sub.choices) <= set(documented())


def test_the_check_finds_what_the_page_does_not_list(tmp_path, monkeypatch):
    import outputs_doc

    doc = documented(PAGE)
    assert doc == {
        "toy": {"out.json": ["runs.<name>.rms_m", "runs.<name>.runs[].t"], "fig_<name>.png": []}
    }
    assert flatten({"a": {"b.c": [{"t": 1}], "e": {}}}) == {("a", "b.c[]", "t")}
    page = tmp_path / "outputs.md"
    page.write_text(PAGE)
    monkeypatch.setattr(outputs_doc, "DOC", page)
    run = tmp_path / "run"
    run.mkdir()
    (run / "fig_x.png").write_bytes(b"")
    (run / "out.json").write_text(json.dumps({"runs": {"nominal@0.5": {"rms_m": 1, "max_m": 2}}}))
    assert undocumented("toy", run) == ["out.json: runs.nominal@0.5.max_m"]
    (run / "log.txt").write_text("")
    assert undocumented("toy", run)[0] == "log.txt"
    assert undocumented("toy", stdout="{}") == ["stdout"]
    assert undocumented("nothing", run) == ["no section for ladrc-jax nothing"]
