"""flexlink app's JSON API: the same answers as the CLI, and hostile input refused.

The reference for every answer is the CLI itself (``flexlink.cli.main`` in-process,
stdout captured): the API must print nothing else than ``flexlink COMMAND --json``.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import math
import os
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

pytest.importorskip("fastapi")
httpx = pytest.importorskip("httpx")

from flexlink.app import api, background_server  # noqa: E402
from flexlink.cli import main  # noqa: E402

DATA = os.path.join(os.path.dirname(api.__file__), "..", "rig", "data")
THESIS = {"model": "lumped", "kind": "lqr", "Q": "diag(150,1,1,3)", "R": "1", "target_deg": 80}


def cli_json(*argv: str) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(list(argv))
    assert rc in (0, 1), rc
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def url():
    with background_server() as u:
        yield u


@pytest.fixture(scope="module")
def client(url):
    with httpx.Client(base_url=url, timeout=120) as c:
        yield c


def upload(name: str, run: str, *, meta: bool = False) -> dict:
    d = os.path.join(DATA, run)
    with open(os.path.join(d, "log.parquet"), "rb") as fh:
        up = {"name": name, "data": base64.b64encode(fh.read()).decode()}
    if meta:
        with open(os.path.join(d, "meta.json"), encoding="utf-8") as fh:
            up["meta"] = json.load(fh)
    return up


def test_step_equals_cli_for_the_thesis_weights(client):
    r = client.post("/api/step", json={**THESIS, "t_end": 5})
    assert r.status_code == 200, r.text
    ref = cli_json(
        "step", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--target-deg", "80",
        "--json",
    )  # fmt: skip
    assert r.json() == ref
    # the page's call carries the same object
    run = client.post("/api/run", json=THESIS).json()
    assert run["step"] == ref
    assert set(run["curves"]) >= {"t", "theta_deg", "alpha_deg", "V"}
    assert len(run["curves"]["t"]) == len(run["curves"]["V"]) > 100


ARM = {
    "model": "arm", "kind": "lqr", "set": {"N": 2, "zeta": 0.02},
    "target": ["theta_1=30deg", "theta_2=-20deg"], "t_end": 2,
}  # fmt: skip


def test_arm_joint_targets_step_equals_cli(client):
    """The arm's MIMO LQR on the nonlinear arm: /api/step is `step arm --target ... --json`."""
    r = client.post("/api/step", json=ARM)
    assert r.status_code == 200, r.text
    ref = cli_json(
        "step", "arm", "--lqr", "--set", "N=2", "--set", "zeta=0.02",
        "--target", "theta_1=30deg", "--target", "theta_2=-20deg", "--t-end", "2", "--json",
    )  # fmt: skip
    assert _untimed(r.json()) == _untimed(ref)
    assert set(ref["outputs"]) == {"theta_1", "theta_2"}
    run = client.post("/api/run", json=ARM).json()
    assert _untimed(run["step"]) == _untimed(ref)
    arm = run["curves"]["arm"]
    assert arm["n"] == 2 and arm["L"] == [0.5, 0.5]
    n = len(run["curves"]["t"])
    for k in (1, 2):
        for nm in (f"theta_{k}", f"alpha_{k}", f"w_tip_{k}", f"tau_{k}"):
            assert len(arm[nm]) == n > 100, nm
    # the curves end where the metrics say (final value of joint 1, in degrees)
    assert arm["theta_1"][-1] == pytest.approx(
        math.degrees(ref["outputs"]["theta_1"]["final_value"]), abs=1e-4
    )


def test_arm_joint_targets_design_and_csv(client):
    """/api/design is `design arm --target ... --json`; /api/step.csv the arm's own curves."""
    body = {k: v for k, v in ARM.items() if k != "t_end"}
    r = client.post("/api/design", json=body)
    assert r.status_code == 200, r.text
    assert r.json() == cli_json(
        "design", "arm", "--lqr", "--set", "N=2", "--set", "zeta=0.02",
        "--target", "theta_1=30deg", "--target", "theta_2=-20deg", "--json",
    )  # fmt: skip
    csv = client.post("/api/step.csv", json=ARM)
    assert csv.status_code == 200, csv.text
    head = csv.text.splitlines()[0].split(",")
    assert head[0] == "t" and {"theta_2", "w_tip_2", "alpha_2", "tau_2"} <= set(head)
    assert len(csv.text.splitlines()) == 2001 + 1  # every 1 ms sample of 2 s, and the header


def test_step_with_set_spec_and_options_equals_cli(client):
    body = {
        "model": "beam", "set": {"N": 4, "theory": "rayleigh"}, "kind": "lqr", "Q": "1",
        "R": 0.5, "spec": {"settling_time": 1.5}, "vmax": 12, "t_end": 3, "feedforward": True,
    }  # fmt: skip
    ref = cli_json(
        "step", "beam", "--set", "N=4", "--set", "theory=rayleigh", "--lqr", "--Q", "1",
        "--R", "0.5", "--spec", "settling_time=1.5", "--vmax", "12", "--t-end", "3",
        "--feedforward", "--json",
    )  # fmt: skip
    assert client.post("/api/step", json=body).json() == ref
    assert ref["specs"]["table"]["settling_time"]["limit"] == 1.5


def test_place_kind_equals_cli(client):
    poles = "-10,-8+23j,-8-23j,-900"
    r = client.post("/api/step", json={"model": "lumped", "kind": "place", "place": poles})
    assert r.json() == cli_json("step", "lumped", f"--place={poles}", "--json")


def test_design_modes_models_equal_cli(client):
    assert client.post("/api/design", json=THESIS).json() == cli_json(
        "design", "lumped", "--lqr", "--Q", "diag(150,1,1,3)", "--R", "1", "--json"
    )
    assert client.post("/api/design", json={"model": "lumped"}).json() == cli_json(
        "design", "lumped", "--json"
    )
    assert client.post("/api/modes", json={"model": "beam", "set": {"N": 3}}).json() == cli_json(
        "modes", "beam", "--set", "N=3", "--json"
    )
    assert client.get("/api/models").json() == cli_json("models", "--json")


def test_exported_design_is_what_run_experiment_reads(client, tmp_path):
    d = client.post("/api/design", json=THESIS).json()
    p = tmp_path / "design.json"
    p.write_text(json.dumps(d))
    via_file = cli_json("step", "lumped", "--design", str(p), "--json")
    assert via_file["K"] == client.post("/api/step", json=THESIS).json()["K"]


def test_compare_and_identify_an_uploaded_log_equal_cli(client):
    for run, target in [("voltage_step", 30.0), ("voltage_pulse", 10.0)]:
        opts, argv = {"target": target}, ["--target", repr(target)]
        ref = cli_json("compare", os.path.join(DATA, run), "lumped", *argv, "--json")
        body = {"model": "lumped", "log": upload("log.parquet", run, meta=True), **opts}
        r = client.post("/api/compare", json=body)
        assert r.status_code == 200, r.text
        got = r.json()["compare"]
        assert got["log"] == "log.parquet"  # the uploaded file's name, not a server path
        assert _drop_paths(got) == _drop_paths(ref)
        assert len(r.json()["traces"]["t"]) > 100
    ref_id = cli_json("identify", os.path.join(DATA, "free_vibration"), "--json")
    r = client.post(
        "/api/identify", json={"log": upload("fv.parquet", "free_vibration", meta=True)}
    )
    assert r.status_code == 200, r.text
    assert _drop_paths(r.json()) == _drop_paths(ref_id)


def test_closed_loop_compare_uses_the_uploaded_meta(client):
    log = os.path.join(DATA, "lqr")
    ref = cli_json("compare", log, "lumped", "--closed-loop", "--json")
    body = {"model": "lumped", "closed_loop": True, "log": upload("log.parquet", "lqr", meta=True)}
    got = client.post("/api/compare", json=body).json()["compare"]
    assert got["mode"] == "closed-loop"
    assert got["fit"] == ref["fit"]


def _drop_paths(d):
    if isinstance(d, dict):
        return {k: _drop_paths(v) for k, v in d.items() if k not in ("log", "source")}
    return d


HOSTILE = [
    (
        {**THESIS, "Q": "__import__('os').system('touch /tmp/flexlink-pwned')"},
        422,
        "Q: cannot parse",
    ),
    ({**THESIS, "set": {"Ks": "__import__('os').getcwd()"}}, 422, "must be a number"),
    ({**THESIS, "set": {"Ks": "().__class__.__base__"}}, 422, "must be a number"),
    ({**THESIS, "model": "beam", "set": {"N": 10**9}}, 413, "limit"),
    ({**THESIS, "model": "thesis-rayleigh", "set": {"N": 100000}}, 413, "limit"),
    ({**THESIS, "model": "/etc/passwd"}, 400, "never other files"),
    ({**THESIS, "model": "../../models/data/x.toml"}, 400, "never other files"),
    ({**THESIS, "plot": "/tmp/flexlink-pwned.png"}, 400, "server files"),
    ({**THESIS, "csv": "/tmp/flexlink-pwned.csv"}, 400, "server files"),
    ({"model": "lumped", "kind": "design", "design": "/etc/passwd"}, 400, "reads a file"),
    ({**THESIS, "t_end": 1e9}, 413, "samples"),
    ({**THESIS, "Q": "diag(" + ",".join(["1"] * 5000) + ")"}, 413, "characters"),
    ({**THESIS, "kind": "lqr; rm -rf /"}, 400, "unknown kind"),
    ({**THESIS, "no_such_option": 1}, 400, "unknown option"),
    ({**THESIS, "target_deg": "eighty"}, 400, "invalid float"),
    ({**THESIS, "target_deg": 0}, 422, "non-zero"),
    ([1, 2, 3], 400, "JSON object"),
]


@pytest.mark.parametrize("body,status,message", HOSTILE)
def test_hostile_inputs_refused_and_server_unaffected(client, body, status, message):
    r = client.post("/api/step", json=body)
    assert r.status_code == status, r.text
    assert message in r.json()["error"]
    assert not os.path.exists("/tmp/flexlink-pwned")
    assert client.post("/api/step", json=THESIS).status_code == 200


def test_huge_and_malformed_bodies_refused(client):
    r = client.post("/api/step", content=b"{" * 1_000_000)
    assert r.status_code == 413
    r = client.post("/api/step", content=b"{not json")
    assert r.status_code == 400 and "not JSON" in r.json()["error"]
    # a 100 MB upload is refused (by its Content-Length, before it is read)
    big = b"A" * (100 * 1024 * 1024)
    r = client.post("/api/compare", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "limit" in r.json()["error"]
    assert client.post("/api/step", json=THESIS).status_code == 200


@pytest.mark.parametrize(
    "name", ["../../etc/passwd.csv", "/tmp/x.parquet", "a\\b.csv", "..", "run.exe", ""]
)
def test_upload_file_names_are_names_not_paths(client, name):
    body = {"model": "lumped", "log": upload("x.parquet", "voltage_step")}
    body["log"]["name"] = name
    r = client.post("/api/compare", json=body)
    assert r.status_code == 400, r.text
    assert "log.name" in r.json()["error"]


def test_broken_uploads_refused_with_the_importers_message(client, monkeypatch):
    made = []  # the server runs in this process: record the upload directories it makes
    real = tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda *a, **k: made.append(real(*a, **k)) or made[-1])
    bad = {"name": "mine.csv", "data": base64.b64encode(b"t,theta\n0,1\n0.001,2\n").decode()}
    r = client.post("/api/compare", json={"model": "lumped", "log": bad})
    assert r.status_code == 422 and "alpha" in r.json()["error"], r.text
    assert r.json()["error"].startswith("mine.csv")  # named as uploaded, not a server path
    assert "/dev/shm" not in r.json()["error"] and "flexlink-upload" not in r.json()["error"]
    r = client.post(
        "/api/compare", json={"model": "lumped", "log": {"name": "a.csv", "data": "@@"}}
    )
    assert r.status_code == 400 and "base64" in r.json()["error"]
    # nothing left behind in the in-memory upload area
    assert made and not [d for d in made if os.path.exists(d)]


def test_twenty_concurrent_requests_served(client, url):
    bodies = [
        {**THESIS, "Q": f"diag({100 + i},1,1,3)"} if i % 2 else {"model": "beam", "set": {"N": 2 + i % 4}, "kind": "lqr"}
        for i in range(20)
    ]  # fmt: skip

    def post(b):
        with httpx.Client(base_url=url, timeout=120) as c:
            return c.post("/api/run", json=b, headers={"X-Flexlink-Client": "page"})

    with ThreadPoolExecutor(20) as ex:
        rs = list(ex.map(post, bodies))
    assert [r.status_code for r in rs] == [200] * 20
    assert all("settling_time" in r.json()["step"] for r in rs)


def test_older_request_of_a_page_is_superseded(client):
    h = {"X-Flexlink-Client": "test-seq"}
    assert (
        client.post("/api/run", json=THESIS, headers={**h, "X-Flexlink-Seq": "5"}).status_code
        == 200
    )
    r = client.post("/api/run", json=THESIS, headers={**h, "X-Flexlink-Seq": "3"})
    assert r.status_code == 409 and "superseded" in r.json()["error"]


def test_automatic_design_in_a_worker_equals_cli_and_reports_progress(client):
    ref = cli_json("step", "lumped", "--auto", "--t-end", "2", "--json")
    seen = []
    finished = threading.Event()

    def poll():
        while True:  # until the design's answer has arrived, then once more
            last = finished.is_set()
            r = client.get("/api/progress/auto-test")
            if r.status_code == 200:
                seen.append(r.json()["progress"])
            if last:
                return
            time.sleep(0.05)

    t = threading.Thread(target=poll)
    t.start()
    r = client.post(
        "/api/step",
        json={"model": "lumped", "kind": "auto", "t_end": 2},
        headers={"X-Flexlink-Job": "auto-test"},
    )
    finished.set()
    t.join()
    assert r.status_code == 200, r.text
    assert r.json() == ref
    assert seen and seen[-1] == 1.0
    assert any(0 < p < 1 for p in seen)  # partial progress was reported


def test_automatic_design_cancelled(client, url):
    result = {}

    def run():
        with httpx.Client(base_url=url, timeout=120) as c:
            result["r"] = c.post(
                "/api/run",
                json={"model": "beam", "set": {"N": 10}, "kind": "auto"},
                headers={"X-Flexlink-Job": "cancel-test"},
            )

    t = threading.Thread(target=run)
    t0 = time.monotonic()
    t.start()
    for _ in range(400):
        r = client.get("/api/progress/cancel-test")
        if r.status_code == 200 and r.json()["state"] == "running":
            break
        time.sleep(0.05)
    assert client.post("/api/cancel/cancel-test").status_code == 200
    t.join(timeout=60)
    assert result["r"].status_code == 409 and "cancelled" in result["r"].json()["error"]
    assert time.monotonic() - t0 < 30  # the full design takes longer than this
    assert client.post("/api/step", json=THESIS).status_code == 200


def test_kinds_come_from_the_step_parser(client):
    k = client.get("/api/kinds").json()
    assert [x["kind"] for x in k["kinds"]][:3] == ["lqr", "place", "auto"]
    names = {o["name"]: o for o in k["options"]}
    assert "lqr" in names["Q"]["kinds"] and "auto" in names["seed"]["kinds"]
    assert "design" not in [x["kind"] for x in k["kinds"]]  # it reads a server file
    assert k["spec_defaults"]["settling_time"] == 1.0  # Table 5.1


def test_page_is_self_contained(client):
    html = client.get("/").text
    assert "http://" not in html.replace('xmlns="http://www.w3.org/2000/svg"', "")
    assert "https://" not in html
    for asset in ("/static/app.js", "/static/plot.js", "/static/app.css"):
        r = client.get(asset)
        assert r.status_code == 200
        assert "https://" not in r.text
    assert "default-src 'self'" in client.get("/").headers["content-security-policy"]


def test_cli_app_warns_off_loopback(capsys, monkeypatch):
    import flexlink.app as app_mod
    from flexlink.cli.app import BLAS_ENV

    calls = []
    monkeypatch.setattr("uvicorn.run", lambda *a, **k: calls.append(k))
    for var in BLAS_ENV:
        monkeypatch.delenv(var, raising=False)
    assert main(["app", "--host", "0.0.0.0", "--port", "8051"]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "0.0.0.0" in err
    assert calls[0]["host"] == "0.0.0.0" and calls[0]["port"] == 8051
    assert all(os.environ[v] == "1" for v in BLAS_ENV)  # one BLAS thread per computation
    assert main(["app"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert calls[1]["host"] == "127.0.0.1" and calls[1]["port"] == 8050
    assert app_mod.is_loopback("::1")
    assert main(["app", "--port", "70000"]) == 2


def _untimed(d: dict) -> dict:
    """Without the controller's measured computing time (differs run to run)."""
    return {k: v for k, v in d.items() if k != "time_per_sample_s"}


def test_sampled_controller_kinds_equal_cli(client):
    kinds = [k["kind"] for k in client.get("/api/kinds").json()["kinds"]]
    if "pid" not in kinds:
        pytest.skip("this CLI has no --pid")
    body = {"model": "lumped", "kind": "pid", "kp": 20, "kd": 1.5}
    ref = _untimed(cli_json("step", "lumped", "--pid", "--kp", "20", "--kd", "1.5", "--json"))
    assert _untimed(client.post("/api/step", json=body).json()) == ref
    run = client.post("/api/run", json=body).json()
    assert _untimed(run["step"]) == ref and len(run["curves"]["t"]) > 100
    # a worker kind (sliding mode) gives the CLI's answer too
    ref = _untimed(cli_json("step", "lumped", "--smc", "--json"))
    r = client.post("/api/step", json={"model": "lumped", "kind": "smc"})
    assert r.status_code == 200, r.text
    assert _untimed(r.json()) == ref
