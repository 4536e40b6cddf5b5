"""The ``gnncoord`` command contract (SPEC section 5): outputs, exit codes, error lines, start-up."""

import json
import subprocess
import sys

import pytest
from test_instance import MALFORMED, VALID

from gnncoord.cli import main


def run(*args):
    """Run the CLI in-process; returns (exit code, stdout, stderr)."""
    return subprocess.run([sys.executable, "-m", "gnncoord", *map(str, args)], capture_output=True, text=True)


def call(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error_line(code, err, expected_code=2, *words):
    assert code == expected_code
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0]


@pytest.mark.parametrize("bad,words", MALFORMED[:12], ids=[w[0] for _, w in MALFORMED[:12]])
def test_malformed_file_exits_2_with_one_error_line(tmp_path, capsys, bad, words):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    code, out, err = call(capsys, "solve", path, "--method", "jsg", "--json")
    assert_one_error_line(code, err, 2, str(path), words[0])
    assert out == ""


@pytest.mark.parametrize("content,words", [
    ("", ["empty"]), ("{", ["invalid JSON"]), ("[1, 2]", ["JSON object"]), ('"x"', ["JSON object"]),
])
def test_unparseable_files(tmp_path, capsys, content, words):
    path = tmp_path / "bad.json"
    path.write_text(content)
    code, _, err = call(capsys, "solve", path)
    assert_one_error_line(code, err, 2, *words)


def test_missing_file_and_bad_flags(tmp_path, capsys):
    code, _, err = call(capsys, "solve", tmp_path / "nope.json")
    assert_one_error_line(code, err, 2, "nope.json", "no such file")
    good = tmp_path / "good.json"
    good.write_text(json.dumps(VALID))
    for args, word in [(["--method", "magic"], "--method"), (["--time-limit", "-3"], "--time-limit"),
                       (["--time-limit", "soon"], "--time-limit"), (["--bogus"], "--bogus")]:
        code, _, err = call(capsys, "solve", good, *args)
        assert_one_error_line(code, err, 2, word)
    code, _, err = call(capsys, "generate", "--nodes", "1", "--agents", "2", "--density", "dense", "--seed", "0")
    assert_one_error_line(code, err, 2, "--nodes")
    code, _, err = call(capsys, "generate", "--nodes", "5", "--agents", "2", "--density", "thick", "--seed", "0")
    assert_one_error_line(code, err, 2, "--density")
    three_agents = {**VALID, "starts": [0, 0, 0], "goals": [3, 3, 3]}
    three = tmp_path / "three.json"
    three.write_text(json.dumps(three_agents))
    code, _, err = call(capsys, "solve", three, "--method", "cjsg")
    assert_one_error_line(code, err, 2, "2 agents")


def test_generate_is_deterministic_and_solvable(tmp_path):
    a = run("generate", "--nodes", 9, "--agents", 3, "--density", "moderate", "--seed", 7)
    b = run("generate", "--nodes", 9, "--agents", 3, "--density", "moderate", "--seed", 7)
    c = run("generate", "--nodes", 9, "--agents", 3, "--density", "moderate", "--seed", 8)
    assert a.returncode == 0 and a.stdout == b.stdout != c.stdout
    inst = json.loads(a.stdout)
    assert inst["num_nodes"] == 9 and len(inst["starts"]) == 3
    out = tmp_path / "x.json"
    assert run("generate", "--nodes", 9, "--agents", 3, "--density", "moderate", "--seed", 7, "--out", out).returncode == 0
    assert out.read_text() == a.stdout


def test_solve_json_fields_and_collection_order(tmp_path, capsys):
    coll = tmp_path / "many.jsonl"
    code, _, _ = call(capsys, "generate", "--nodes", 6, "--agents", 2, "--density", "dense", "--seed", 1,
                      "--count", 4, "--out", coll)
    assert code == 0 and len(coll.read_text().splitlines()) == 4
    results = {}
    for method in ("jsg", "cjsg", "naive"):
        code, out, err = call(capsys, "solve", coll, "--method", method, "--json")
        assert code == 0, err
        lines = [json.loads(line) for line in out.splitlines()]
        assert len(lines) == 4
        for rec in lines:
            assert {"method", "cost", "steps", "plan", "optimal", "time_s"} <= rec.keys()
            assert rec["method"] == method and rec["steps"] == len(rec["plan"])
        results[method] = [rec["cost"] for rec in lines]
    assert results["jsg"] == pytest.approx(results["cjsg"])
    assert all(n >= j - 1e-9 for n, j in zip(results["naive"], results["jsg"]))
    single = tmp_path / "one.json"
    single.write_text(coll.read_text().splitlines()[2])
    _, out, _ = call(capsys, "solve", single, "--method", "jsg", "--json")
    assert json.loads(out)["cost"] == pytest.approx(results["jsg"][2])


def test_budget_exit_3_writes_nothing(tmp_path, capsys):
    big = tmp_path / "big.json"
    call(capsys, "generate", "--nodes", 25, "--agents", 4, "--density", "dense", "--seed", 0, "--out", big)
    code, out, err = call(capsys, "solve", big, "--method", "jsg", "--json")
    assert_one_error_line(code, err, 3, "budget")
    assert out == ""


def test_render_with_plan_and_bad_plan(tmp_path, capsys):
    inst = tmp_path / "i.json"
    inst.write_text(json.dumps(VALID))
    plan = tmp_path / "plan.json"
    code, out, _ = call(capsys, "solve", inst, "--method", "jsg", "--json")
    plan.write_text(out)
    png = tmp_path / "pic.png"
    code, _, err = call(capsys, "render", inst, "--plan", plan, "--out", png)
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    plan.write_text("[[3, 3]]")  # node 3 is not adjacent to the start 0
    code, _, err = call(capsys, "render", inst, "--plan", plan, "--out", tmp_path / "no.png")
    assert_one_error_line(code, err, 2, "--plan", "step 0")
    assert not (tmp_path / "no.png").exists()


def test_solve_path_does_not_import_torch(tmp_path):
    inst = tmp_path / "i.json"
    inst.write_text(run("generate", "--nodes", 10, "--agents", 2, "--density", "moderate", "--seed", 0).stdout)
    probe = ("import sys, gnncoord.cli as c; c.main(['solve', sys.argv[1], '--json']); "
             "assert 'torch' not in sys.modules, 'torch imported'")
    result = subprocess.run([sys.executable, "-c", probe, str(inst)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


# ---------------------------------------------------------------------- size limits and hostile input
def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("mutation,words", [
    ({"num_nodes": 10**9}, ["num_nodes", "10,000,000"]),
    ({"starts": [0] * 100_000, "goals": [3] * 100_000}, ["starts", "100,000 agents", "10,000"]),
    ({"edges": [{"u": 0, "v": 1, "cost": 1e308}, {"u": 1, "v": 2, "cost": 1e308}, {"u": 2, "v": 3, "cost": 1.0}],
      "risky_edges": []}, ["costs too large"]),
    ({"edges": [{"u": 0, "v": 1, "cost": 1e300}, {"u": 1, "v": 2, "cost": 2.0}, {"u": 2, "v": 3, "cost": 1.0}]},
     ["costs too large", "1e+300"]),
])
def test_oversized_instances_exit_2(tmp_path, capsys, mutation, words):
    path = _write(tmp_path, "big.json", json.dumps({**VALID, **mutation}))
    for method in ("naive", "astar"):
        code, out, err = call(capsys, "solve", path, "--method", method)
        assert_one_error_line(code, err, 2, str(path), *words)
        assert out == ""


def test_hostile_json_exits_2(tmp_path, capsys, monkeypatch):
    import gnncoord.instance as instance_module

    cases = [
        (_write(tmp_path, "deep.json", "[" * 100_000 + "]" * 100_000), ["deep.json", "nested too deeply"]),
        (_write(tmp_path, "deep.jsonl", json.dumps(VALID) + "\n" + "[" * 100_000 + "\n"),
         ["deep.jsonl line 2", "nested too deeply"]),
        (_write(tmp_path, "digits.json", json.dumps({**VALID, "num_nodes": 0}).replace(": 0", ": " + "7" * 10_000)),
         ["digits.json", "invalid JSON"]),
    ]
    for path, words in cases:
        code, out, err = call(capsys, "solve", path)
        assert_one_error_line(code, err, 2, *words)
    monkeypatch.setattr(instance_module, "MAX_FILE_BYTES", 64)
    code, _, err = call(capsys, "solve", _write(tmp_path, "ok.json", json.dumps(VALID)))
    assert_one_error_line(code, err, 2, "ok.json", "above the limit of 64 bytes")


def test_hostile_json_exits_2_as_a_subprocess(tmp_path):
    path = _write(tmp_path, "deep.json", '{"num_nodes": ' * 100_000 + "4" + "}" * 100_000)
    res = run("solve", path)
    assert_one_error_line(res.returncode, res.stderr, 2, "nested too deeply")
    res = run("render", path, "--out", tmp_path / "x.png")
    assert_one_error_line(res.returncode, res.stderr, 2, "nested too deeply")


@pytest.mark.parametrize("args,words", [
    (["generate", "--nodes", 10**9, "--agents", 2, "--density", "sparse", "--seed", 0], ["--nodes", "10,000,000"]),
    (["generate", "--family", "roadmap", "--nodes", 10**12, "--agents", 2, "--seed", 0], ["--nodes", "limit"]),
    (["generate", "--nodes", 10, "--agents", 10**6, "--density", "sparse", "--seed", 0], ["--agents", "10,000"]),
    (["make-eval-set", "--nodes", 10**9, "--agents", 2, "--out-dir", "x"], ["--nodes", "limit"]),
    (["make-eval-set", "--nodes", 10, "--agents", 10**5, "--out-dir", "x"], ["--agents", "limit"]),
])
def test_oversized_generate_exits_2_before_allocating(capsys, args, words):
    code, out, err = call(capsys, *args)
    assert_one_error_line(code, err, 2, *words)
    assert out == ""


def test_out_of_memory_and_undrawable_exit_2(tmp_path, capsys, monkeypatch):
    import gnncoord.cli as cli_module
    import gnncoord.render as render_module

    path = _write(tmp_path, "ok.json", json.dumps(VALID))
    monkeypatch.setattr(render_module, "RENDER_MAX_NODES", 3)
    code, _, err = call(capsys, "render", path, "--out", tmp_path / "x.png", "--solve", "naive")
    assert_one_error_line(code, err, 2, "ok.json", "rendering is limited to 3")

    def no_memory(path):
        raise MemoryError

    monkeypatch.setattr(cli_module, "load_instances", no_memory)  # the name the command calls
    code, _, err = call(capsys, "solve", path)
    assert_one_error_line(code, err, 2, "out of memory")
