"""Security properties: where the dashboard listens, what an import may contain, which files the
GUI may open, and that files the CLI writes are never seen half-written.

* The dashboard binds 127.0.0.1 unless told otherwise, and says so loudly when told otherwise.
* Imports are JSON only (no pickle, no eval, anywhere in the package), size-limited to 1 MB, and
  a file on disk is never read past that limit.
* The GUI loads presets only from its presets folder, by name: ``../``, absolute paths,
  symlinks that leave the folder and other tricks are refused.
* ``write_atomic`` (every file the CLI and the reproduction write) leaves the old file or
  nothing when interrupted at any point, and no temporary files behind.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import io
import json
import marshal
import os
import pickle
import tracemalloc
import types
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import psutil
import pytest

from uuv_dash import cli, files
from uuv_dash import config as conf
from uuv_dash.config import ConfigError
from uuv_dash.dashboard import files as dash_files
from uuv_dash.presets import load_preset, preset_names

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "uuv_dash"
PRESETS = ROOT / "presets"
SOURCES = [*sorted(PACKAGE.rglob("*.py")), ROOT / "app.py"]


# ---------------------------------------------------------------------------------------------
# Where the dashboard listens
# ---------------------------------------------------------------------------------------------


def _listening(port: int) -> list[str]:
    return [c.laddr.ip for c in psutil.Process().net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.laddr.port == port]


@contextlib.contextmanager
def dashboard(**kw: Any) -> Iterator[Any]:
    from uuv_dash.dashboard.server import Dashboard

    with contextlib.redirect_stdout(io.StringIO()):  # viser's start-up banner
        dash = Dashboard(conf.load(str(PRESETS / "spiral.json")), preset="spiral",
                         presets_dir=PRESETS, port=0, playing=False, **kw)
    try:
        yield dash
    finally:
        dash.stop()


def test_dashboard_listens_on_loopback_only_by_default(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    with dashboard() as dash:
        assert dash.server.get_host() == "127.0.0.1"
        assert _listening(dash.port) == ["127.0.0.1"]
    assert "warning" not in capsys.readouterr().err


def test_dashboard_command_defaults_to_loopback() -> None:
    assert cli.build_parser().parse_args(["dash"]).host == "127.0.0.1"


def test_binding_elsewhere_warns(capsys: pytest.CaptureFixture[str]) -> None:
    # 127.0.0.2 is loopback too (nothing is exposed by the test), but it is not one of the
    # names the dashboard treats as local, which is what is checked.
    with dashboard(host="127.0.0.2") as dash:
        assert _listening(dash.port) == ["127.0.0.2"]
    err = capsys.readouterr().err
    assert "warning" in err and "127.0.0.2" in err and "anyone" in err


# ---------------------------------------------------------------------------------------------
# JSON only, size-limited
# ---------------------------------------------------------------------------------------------

FORBIDDEN_MODULES = {"pickle", "cPickle", "dill", "shelve", "marshal", "yaml", "jsonpickle"}
FORBIDDEN_CALLS = {"eval", "exec", "compile", "execfile"}


def _violations(source: str) -> list[str]:
    """Imports of code-running deserialisers and calls of eval/exec in ``source``."""
    tree = ast.parse(source)
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] in FORBIDDEN_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.split(".")[0] in FORBIDDEN_MODULES:
                found.append(node.module)
        elif isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name) and f.id in FORBIDDEN_CALLS:
                found.append(f"{f.id}()")
            if isinstance(f, ast.Attribute) and f.attr in ("loads", "load") and isinstance(
                    f.value, ast.Name) and f.value.id in FORBIDDEN_MODULES:
                found.append(f"{f.value.id}.{f.attr}()")
            for kw in node.keywords:  # numpy's pickle door
                if kw.arg == "allow_pickle" and not (isinstance(kw.value, ast.Constant)
                                                     and kw.value.value is False):
                    found.append("allow_pickle")
    return found


def test_no_pickle_and_no_eval_anywhere_in_the_package() -> None:
    assert len(SOURCES) > 10
    found = {str(p.relative_to(ROOT)): v for p in SOURCES
             if (v := _violations(p.read_text(encoding="utf-8")))}
    assert found == {}


def test_the_scan_would_catch_a_pickle() -> None:
    bad = ("import pickle\nfrom yaml import load\nx = eval('1')\n"
           "import numpy as np\nnp.load('f', allow_pickle=True)\nimport marshal as m\n")
    assert sorted(_violations(bad)) == ["allow_pickle", "eval()", "marshal", "pickle", "yaml"]


MARKERS = ("system", "pwned", "__reduce__", "py/object")


@pytest.fixture
def no_code_loading(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Unpickling fails the test if it is called at all; ``eval``/``exec`` are watched (typing
    evaluates the config's own string annotations with them) and must never see the document."""

    def forbidden(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("a code-running deserialiser was called")

    for mod, name in ((pickle, "loads"), (pickle, "load"), (pickle, "Unpickler"),
                      (marshal, "loads")):
        monkeypatch.setattr(mod, name, forbidden)
    seen: list[str] = []

    def watch(real: Any) -> Any:
        def wrapper(code: Any, *args: Any) -> Any:
            if isinstance(code, types.CodeType):
                seen.append(" ".join(map(str, (*code.co_names, *code.co_consts))))
            else:
                seen.append(str(code))
            return real(code, *args)
        return wrapper

    monkeypatch.setattr(builtins, "eval", watch(builtins.eval))
    monkeypatch.setattr(builtins, "exec", watch(builtins.exec))
    yield seen
    assert not [s for s in seen if any(m in s for m in MARKERS)], "the document was evaluated"


@pytest.mark.parametrize("payload", [
    pickle.dumps(conf.RunConfig()),
    pickle.dumps({"name": "x"}, protocol=0),
    b"cos\nsystem\n(S'echo pwned'\ntR.",
    b"__import__('os').system('echo pwned')",
    b"{'name': 'python dict literal'}",
    b"name: yaml\nmpc:\n  np: 3\n",
    b'{"name": {"__class__": "RunConfig", "py/object": "os.system"}}',
    b'{"__reduce__": ["os.system", ["echo pwned"]]}',
], ids=["pickle", "pickle-0", "pickle-opcodes", "python", "dict-literal", "yaml", "tagged",
        "reduce"])
def test_non_json_imports_are_refused_without_running_code(payload: bytes,
                                                           no_code_loading: list[str]) -> None:
    with pytest.raises(ConfigError):
        dash_files.import_bytes(payload)
    with pytest.raises(ConfigError):
        conf.loads(payload)


def test_valid_json_still_loads_with_deserialisers_disabled(no_code_loading: list[str]
                                                           ) -> None:
    cfg = conf.with_values(conf.load(str(PRESETS / "spiral.json")),
                           {"name": "os.system('echo pwned')", "description": "__reduce__"})
    assert dash_files.import_bytes(conf.dumps(cfg).encode()) == cfg  # strings stay strings


def test_a_huge_file_is_not_read_past_the_limit(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    with big.open("wb") as fh:  # sparse: 200 MB on paper, nothing on disk
        fh.truncate(200 * conf.MAX_DOCUMENT_BYTES)
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError) as info:
            conf.load(str(big))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.path == "" and "too large" in info.value.message
    assert peak < 4 * conf.MAX_DOCUMENT_BYTES  # one limit's worth (+ a decode), not 200 MB


def test_upload_limit_matches_the_document_limit() -> None:
    assert dash_files.MAX_UPLOAD_BYTES == conf.MAX_DOCUMENT_BYTES == 1_000_000


def test_size_limit_counts_bytes_for_text_too() -> None:
    """Regression: a str used to be measured in characters (up to 4 MB of UTF-8 passed)."""
    text = '{"name": "' + "\u20ac" * 400_000 + '"}'  # 1.2 MB of UTF-8
    with pytest.raises(ConfigError) as info:
        conf.parse_json(text)
    assert "too large" in info.value.message


# ---------------------------------------------------------------------------------------------
# Presets: only by name, only from the folder
# ---------------------------------------------------------------------------------------------


@pytest.fixture
def preset_tree(tmp_path: Path) -> Path:
    """presets/ with two good presets and tricks; a secret config outside it."""
    folder = tmp_path / "presets"
    folder.mkdir()
    good = conf.dumps(conf.RunConfig(name="good"))
    (folder / "a.json").write_text(good, encoding="utf-8")
    (folder / "b.json").write_text(good, encoding="utf-8")
    (folder / "notes.txt").write_text("not a preset", encoding="utf-8")
    (folder / "dir.json").mkdir()
    (folder / "sub").mkdir()
    (folder / "sub" / "nested.json").write_text(good, encoding="utf-8")
    secret = tmp_path / "secret.json"
    secret.write_text(conf.dumps(conf.RunConfig(name="secret")), encoding="utf-8")
    (folder / "link-out.json").symlink_to(secret)
    (folder / "link-in.json").symlink_to(folder / "a.json")
    return folder


def test_only_regular_json_files_inside_the_folder_are_listed(preset_tree: Path) -> None:
    assert preset_names(preset_tree) == ["a", "b", "link-in"]


@pytest.mark.parametrize("name", [
    "../secret", "..\\secret", "sub/nested", "sub/../a", "./a", "a.json", "/etc/passwd",
    "link-out", "dir", "notes", "", ".", "..", "a\x00", "A", " a", "a ", "%2e%2e/secret",
    "../presets/a", "~/a", "a" * 10_000,
])
def test_preset_names_that_are_not_offered_are_refused(preset_tree: Path, name: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_preset(name, preset_tree)
    assert "no preset called" in info.value.message


def test_offered_presets_load(preset_tree: Path) -> None:
    cfg = load_preset("a", preset_tree)
    assert cfg.name == "good" and cfg.meta.preset == "a"


def test_the_real_presets_folder_lists_the_shipped_presets() -> None:
    assert set(preset_names(PRESETS)) == {p.stem for p in PRESETS.glob("*.json")}


def test_the_dashboard_finds_the_shipped_presets_from_any_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Started elsewhere than the checkout, the preset dropdown still offers the shipped
    presets (through the package, not the working directory), and choosing one loads it."""
    from uuv_dash.dashboard.server import Dashboard

    monkeypatch.chdir(tmp_path)
    with contextlib.redirect_stdout(io.StringIO()):
        dash = Dashboard(conf.load(str(PRESETS / "spiral.json")), preset="spiral", port=0,
                         playing=False)
    try:
        offered = dash.panels.preset.options
        # every shipped preset, whatever its vehicle (docs/dashboard.md)
        from uuv_dash.presets import preset_names

        assert set(offered) >= set(preset_names(PRESETS)) and "spiral" in offered
        assert dash.panels.preset.value == "spiral"
        loaded: list[Any] = []
        monkeypatch.setattr(dash.runner, "load_config", lambda *a, **k: loaded.append(a))
        dash.panels.preset.value = "polyline"
        dash.panels._load_preset(FakeClient())
        shipped = conf.load(str(PRESETS / "polyline.json"))
        [(cfg, *_)] = loaded
        assert cfg.meta.preset == "polyline" and replace(cfg, meta=shipped.meta) == shipped
    finally:
        dash.stop()


class FakeClient:
    def __init__(self) -> None:
        self.notes: list[tuple[str, str]] = []

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


@pytest.fixture(scope="module")
def dash() -> Iterator[Any]:
    with dashboard() as d:
        yield d


def test_gui_preset_choice_cannot_escape_the_folder(dash: Any,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """A browser could send any string as the dropdown value; the handler must refuse it."""
    client = FakeClient()
    loaded: list[Any] = []
    monkeypatch.setattr(dash.runner, "load_config", lambda *a, **k: loaded.append(a))
    for name in ("../pyproject", "../tests/../presets/spiral", "/etc/passwd", "spiral.json"):
        monkeypatch.setattr(dash.panels, "preset", types.SimpleNamespace(value=name))
        dash.panels._load_preset(client)
    assert loaded == []
    assert [t for t, _ in client.notes] == ["Preset not loaded"] * 4
    monkeypatch.setattr(dash.panels, "preset", types.SimpleNamespace(value="polyline"))
    dash.panels._load_preset(client)
    assert len(loaded) == 1 and loaded[0][0].name == "polyline"


def _upload(dash: Any, monkeypatch: pytest.MonkeyPatch, content: bytes
            ) -> tuple[FakeClient, list[Any]]:
    from viser._gui_handles import UploadedFile

    client = FakeClient()
    loaded: list[Any] = []
    monkeypatch.setattr(dash.runner, "load_config", lambda *a, **k: loaded.append(a))
    monkeypatch.setattr(dash.panels, "upload",
                        types.SimpleNamespace(value=UploadedFile("x.json", content)))
    dash.panels._on_upload(types.SimpleNamespace(client=client))
    return client, loaded


@pytest.mark.parametrize("content", [pickle.dumps(conf.RunConfig()),
                                     b" " * (dash_files.MAX_UPLOAD_BYTES + 1),
                                     b'{"mpc": {"np": 0}}', b"\xff\xfe"],
                         ids=["pickle", "oversized", "out-of-range", "not-utf8"])
def test_gui_upload_refuses_bad_files_with_a_notification(dash: Any, content: bytes,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    client, loaded = _upload(dash, monkeypatch, content)
    assert loaded == []
    assert len(client.notes) == 1 and client.notes[0][0].startswith("Import rejected")


def test_gui_upload_accepts_a_valid_export(dash: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = conf.with_values(conf.RunConfig(), {"mpc.np": 7})
    client, loaded = _upload(dash, monkeypatch, dash_files.export_bytes(cfg, "mine"))
    assert len(loaded) == 1 and loaded[0][0].mpc.np == 7
    assert client.notes[0][0] == "Config imported"


def test_gui_upload_of_a_loader_crasher_is_refused_politely(dash: Any,
                                                            monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """Regression: an upload that made the loader raise OverflowError escaped the callback (no
    notification at all)."""
    client, loaded = _upload(dash, monkeypatch, b'{"vehicle": {"mass": 1' + b"0" * 400 + b"}}")
    assert loaded == [] and client.notes and client.notes[0][0].startswith("Import rejected")


# ---------------------------------------------------------------------------------------------
# Atomic writes
# ---------------------------------------------------------------------------------------------

OLD, NEW = "old content\n" * 100, "new content\n" * 5000


def _leftovers(folder: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


class PartialWriter:
    """A file object that writes half of the data, then fails like a full disk."""

    def __init__(self, fh: Any) -> None:
        self.fh = fh

    def __enter__(self) -> PartialWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.fh.close()

    def write(self, data: bytes) -> int:
        self.fh.write(data[: len(data) // 2])
        self.fh.flush()
        raise OSError(28, "No space left on device")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.fh, name)


def _interrupt(how: str, monkeypatch: pytest.MonkeyPatch) -> type[BaseException]:
    """Make ``write_atomic`` fail at one point; returns the exception type to expect."""
    if how == "replace":
        def boom(*_a: Any) -> None:
            raise OSError(5, "I/O error")
        monkeypatch.setattr(os, "replace", boom)
        return OSError
    if how == "fsync":
        def bad_sync(_fd: int) -> None:
            raise OSError(5, "I/O error")
        monkeypatch.setattr(os, "fsync", bad_sync)
        return OSError
    if how == "write":
        real = os.fdopen
        monkeypatch.setattr(os, "fdopen", lambda *a, **k: PartialWriter(real(*a, **k)))
        return OSError
    # Ctrl-C between the write and the rename
    def interrupted(*_a: Any) -> None:
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "replace", interrupted)
    return KeyboardInterrupt


INTERRUPTIONS = ["replace", "fsync", "write", "ctrl-c"]


@pytest.mark.parametrize("how", INTERRUPTIONS)
@pytest.mark.parametrize("existing", [True, False], ids=["old-file", "no-file"])
def test_interrupted_write_leaves_old_content_or_nothing(tmp_path: Path, how: str,
                                                         existing: bool,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    target = tmp_path / "report.json"
    if existing:
        target.write_text(OLD, encoding="utf-8")
    expected = _interrupt(how, monkeypatch)
    with pytest.raises(expected):
        files.write_atomic(target, NEW)
    monkeypatch.undo()
    if existing:
        assert target.read_text(encoding="utf-8") == OLD
    else:
        assert not target.exists()
    assert _leftovers(tmp_path, {"report.json"}) == []


def test_write_atomic_writes_exact_bytes_and_creates_folders(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out.csv"
    files.write_atomic(target, NEW)
    assert target.read_bytes() == NEW.encode()
    files.write_atomic(target, b"\x00\xffbinary")
    assert target.read_bytes() == b"\x00\xffbinary"
    assert _leftovers(target.parent, {"out.csv"}) == []


def test_a_reader_never_sees_a_partial_file(tmp_path: Path) -> None:
    """A reader polling the file while it is rewritten sees only whole versions."""
    import threading

    target = tmp_path / "live.txt"
    versions = {f"v{i}:" + "x" * 200_000 for i in range(2)}
    files.write_atomic(target, sorted(versions)[0])
    seen: set[str] = set()
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            seen.add(target.read_text(encoding="utf-8"))

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for i in range(60):
            files.write_atomic(target, sorted(versions)[i % 2])
    finally:
        stop.set()
        reader.join()
    assert seen and seen <= versions


def _cli_run(tmp_path: Path, *extra: str) -> int:
    cfg = conf.with_values(conf.load(str(PRESETS / "spiral.json")), {"sim.duration": 1.0})
    src = tmp_path / "cfg.json"
    src.write_text(conf.dumps(cfg), encoding="utf-8")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return cli.main(["run", str(src), *extra])


@pytest.mark.parametrize("how", INTERRUPTIONS)
def test_cli_outputs_survive_an_interrupted_write(tmp_path: Path, how: str,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "m.json").write_text(OLD, encoding="utf-8")
    expected = _interrupt(how, monkeypatch)
    with pytest.raises(expected):
        _cli_run(tmp_path, "--json", str(out / "m.json"), "--csv", str(out / "r.csv"))
    monkeypatch.undo()
    assert (out / "m.json").read_text(encoding="utf-8") == OLD
    assert _leftovers(out, {"m.json"}) == []  # r.csv never started, no temporary files
    # and without the fault the same command replaces both files whole
    assert _cli_run(tmp_path, "--json", str(out / "m.json"), "--csv", str(out / "r.csv")) == 0
    assert json.loads((out / "m.json").read_text(encoding="utf-8"))["config"]
    assert _leftovers(out, {"m.json", "r.csv"}) == []


WRITE_ATTRS = {"write_text", "write_bytes", "savefig", "write_html", "write_image", "savetxt",
               "save", "savez", "to_csv", "dump"}


def _plain_writes(source: str) -> list[str]:
    """Calls in ``source`` that write a file directly (not through write_atomic)."""
    tree = ast.parse(source)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if (isinstance(f, ast.Name) and f.id == "open") or (
                isinstance(f, ast.Attribute) and f.attr == "open"):
            modes = [*node.args[1:2], *(k.value for k in node.keywords if k.arg == "mode")]
            for m in modes:
                if not (isinstance(m, ast.Constant) and set(str(m.value)) <= set("rbt")):
                    found.append(f"line {node.lineno}: open() for writing")
        elif isinstance(f, ast.Attribute) and f.attr in WRITE_ATTRS:
            found.append(f"line {node.lineno}: .{f.attr}()")
    return found


def test_every_file_the_package_writes_goes_through_write_atomic() -> None:
    offenders = {str(p.relative_to(ROOT)): w for p in SOURCES
                 if (w := _plain_writes(p.read_text(encoding="utf-8")))}
    assert offenders == {}  # files.write_atomic itself writes through a raw fd


def test_the_write_scan_would_catch_a_plain_write() -> None:
    bad = ("open('a', 'w')\nopen('b', mode='ab')\nPath('c').write_text('x')\n"
           "fig.write_html('d')\nopen('e')\nopen('f', 'rb')\n")
    assert len(_plain_writes(bad)) == 4


def test_written_files_get_the_usual_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        files.write_atomic(tmp_path / "out.csv", "x")
        with open(tmp_path / "plain.csv", "w") as fh:  # what any other tool would produce
            fh.write("x")
    finally:
        os.umask(old)
    mode = (tmp_path / "plain.csv").stat().st_mode & 0o777
    assert mode == 0o644
    assert (tmp_path / "out.csv").stat().st_mode & 0o777 == mode

