"""A real Prometheus (Debian's ``prometheus``) scrapes a real service under load; the dashboard's PromQL runs on it.

Prometheus runs on docker/prometheus/prometheus.yml (target and intervals swapped
for loopback ones) with its alert rules.  After a short mixed load (both models,
bad requests, a gRPC stream with a burst), every expression of the Grafana
dashboard is evaluated through Prometheus's HTTP API and must return data with
sane values; the request counters must equal what the client sent.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
import yaml
from ops_testlib import (
    HTTP_ROUTE,
    MAX_BATCH,
    REPO,
    STREAM_ROUTE,
    LoadCounts,
    Process,
    ServiceProcess,
    camera_jpeg,
    free_port,
    mixed_load,
    prime_stream_counters,
    spawn,
    wait_http,
)
from prometheus_client.parser import text_string_to_metric_families

from service.metrics import STAGES

PROM_DIR = REPO / "docker" / "prometheus"
DASHBOARD = REPO / "docker" / "grafana" / "dashboards" / "grasp-service.json"
SCRAPE_S = 1
LOAD_S = 12.0
HTTP_RATE = 8.0  # good multi-model requests per second (plus half as many single, a quarter bad)
STREAM_FPS = 10.0
BURST = 12  # frames sent at once half-way through the stream: the server must drop some
SETTLE_S = 3.5 * SCRAPE_S  # after the load: the final counters are scraped
# Grafana's variables, as Grafana would fill them for this scrape interval and a short time range.
VARIABLES = {"$__rate_interval": "15s", "$__range": "5m", "$instance": ".+"}
MAX_LATENCY_S = 10.0
QUANTILE = re.compile(r"histogram_quantile\(\s*([0-9.]+)")
CREATED = "_created"  # prometheus_client's creation-time series: not for dashboards
EXPECTED_REASONS = {"unsupported_media_type", "bad_image", "invalid_argument"}


def promtool(*args: str) -> subprocess.CompletedProcess:
    exe = shutil.which("promtool")
    assert exe, "promtool not found: apt-get install prometheus (listed in .ci/apt-packages.txt)"
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=60, check=False)


def test_the_shipped_config_and_rules_are_valid() -> None:
    done = promtool("check", "config", str(PROM_DIR / "prometheus.yml"))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "5 rules found" in done.stdout + done.stderr


def test_alert_rules_pass_their_promtool_unit_tests() -> None:
    done = promtool("test", "rules", str(PROM_DIR / "alerts_test.yml"))
    assert done.returncode == 0, done.stdout + done.stderr


def loopback_config(target: str, out: Path) -> Path:
    """docker/prometheus/prometheus.yml scraping ``target`` every SCRAPE_S, rules by absolute path."""
    cfg = yaml.safe_load((PROM_DIR / "prometheus.yml").read_text())
    cfg["global"].update(scrape_interval=f"{SCRAPE_S}s", evaluation_interval=f"{SCRAPE_S}s")
    cfg["rule_files"] = [str(PROM_DIR / f) for f in cfg["rule_files"]]
    (job,) = [j for j in cfg["scrape_configs"] if j["job_name"] == "grasp"]
    job["static_configs"][0]["targets"] = [target]
    out.write_text(yaml.safe_dump(cfg))
    return out


@dataclass
class Prometheus:
    url: str
    process: Process

    def query(self, expr: str, at: float) -> list[dict]:
        r = httpx.get(f"{self.url}/api/v1/query", params={"query": expr, "time": f"{at:.3f}"}, timeout=30)
        body = r.json()
        assert r.status_code == 200 and body["status"] == "success", (expr, body)
        assert body["data"]["resultType"] == "vector", (expr, body["data"]["resultType"])
        return body["data"]["result"]

    def wait_for(self, expr: str, ok: Callable[[list[dict]], bool], timeout_s: float = 60.0) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if ok(self.query(expr, time.time())):
                return
            time.sleep(SCRAPE_S / 4)
        raise TimeoutError(f"{expr}: condition not met in {timeout_s} s\n{self.process.log_tail()}")


@dataclass
class Scenario:
    prom: Prometheus
    service: ServiceProcess
    counts: LoadCounts
    before: dict[tuple[str, str], float]
    after: dict[tuple[str, str], float]
    at: float  # when the dashboard queries are evaluated


def request_counts(prom: Prometheus, at: float) -> dict[tuple[str, str], float]:
    rows = prom.query('sum by (route, status) (grasp_request_duration_seconds_count{job="grasp"})', at)
    return {(r["metric"]["route"], r["metric"]["status"]): float(r["value"][1]) for r in rows}


def scraped_after(prom: Prometheus, t: float) -> None:
    """Wait until Prometheus holds a sample of the service taken after wall time ``t``."""
    prom.wait_for('timestamp(grasp_ready{job="grasp"})', lambda r: bool(r) and float(r[0]["value"][1]) > t)


@pytest.fixture(scope="module")
def scenario(ops_service: ServiceProcess, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Scenario]:
    exe = shutil.which("prometheus")
    assert exe, "prometheus not found: apt-get install prometheus (listed in .ci/apt-packages.txt)"
    work = tmp_path_factory.mktemp("prometheus")
    cfg = loopback_config(f"127.0.0.1:{ops_service.http_port}", work / "prometheus.yml")
    checked = promtool("check", "config", str(cfg))
    assert checked.returncode == 0, checked.stdout + checked.stderr
    prime_stream_counters(ops_service.grpc_target, camera_jpeg())
    port = free_port()
    process = spawn([exe, f"--config.file={cfg}", f"--storage.tsdb.path={work / 'data'}",
                     f"--web.listen-address=127.0.0.1:{port}", "--log.level=warn"], work / "prometheus.log")
    prom = Prometheus(f"http://127.0.0.1:{port}", process)
    try:
        wait_http(f"{prom.url}/-/ready", process)
        prom.wait_for('up{job="grasp"}', lambda r: bool(r) and r[0]["value"][1] == "1")
        start = time.time()
        scraped_after(prom, start)
        before = request_counts(prom, time.time())
        counts = mixed_load(ops_service.url, ops_service.grpc_target, LOAD_S, HTTP_RATE, STREAM_FPS, BURST)
        done = time.time()
        scraped_after(prom, done + SCRAPE_S)
        at = time.time()
        yield Scenario(prom, ops_service, counts, before, request_counts(prom, at), at)
    finally:
        process.stop()


def test_request_counters_equal_what_the_client_sent(scenario: Scenario) -> None:
    delta = Counter({k: v - scenario.before.get(k, 0.0) for k, v in scenario.after.items()})
    sent = scenario.counts.answered
    http = {k: v for k, v in sent.items() if k[0] == HTTP_ROUTE}
    assert {k: delta[k] for k in http} == http
    assert {k for k, v in delta.items() if k[0] == HTTP_ROUTE and v} == set(http)
    assert delta[(STREAM_ROUTE, "OK")] == sent[(STREAM_ROUTE, "OK")] > 0
    c = scenario.counts
    assert c.stream_dropped > 0 and c.stream_answered + c.stream_dropped == c.stream_sent


def load_dashboard() -> dict:
    return json.loads(DASHBOARD.read_text())


def dashboard_panels() -> list[dict]:
    """Every panel with queries, rows' nested panels included."""
    out = []
    for p in load_dashboard()["panels"]:
        out += [p] if p.get("targets") else []
        out += [q for q in p.get("panels", []) if q.get("targets")]
    return out


def expand(expr: str) -> str:
    for var, value in VARIABLES.items():
        expr = expr.replace(var, value)
    assert "$" not in expr, f"unknown Grafana variable left in {expr}"
    return expr


def _labels(series: dict) -> tuple:
    return tuple(sorted(series["metric"].items()))


# Panel-specific sanity on top of the unit's: (values of every target, results of every target, scenario).
def _ready(values: list[float], *_) -> None:
    assert values == [1.0]


def _batch(values: list[float], *_) -> None:
    assert all(1.0 <= v <= MAX_BATCH for v in values), values


def _queue(values: list[float], *_) -> None:
    assert all(v >= 0 and v == int(v) for v in values), values


def _models(_values: list[float], results: list[list[dict]], s: Scenario) -> None:
    served = set(httpx.get(f"{s.service.url}/v2", timeout=10).json()["models"])
    rows = results[0]
    assert {r["metric"]["model"] for r in rows} == served
    assert all(r["metric"].get("version") for r in rows)


def _stages(_values: list[float], results: list[list[dict]], _s: Scenario) -> None:
    assert {r["metric"]["stage"] for r in results[0]} == set(STAGES)


def _reasons(_values: list[float], results: list[list[dict]], _s: Scenario) -> None:
    assert {r["metric"]["reason"] for r in results[0]} >= EXPECTED_REASONS


def _connections_closed(_values: list[float], results: list[list[dict]], s: Scenario) -> None:
    rates = {(r["metric"]["protocol"], r["metric"]["reason"]): float(r["value"][1]) for r in results[0]}
    assert s.counts.idle_closed == 1 and rates[("http", "header_timeout")] > 0, rates


def _stream_outcomes(_values: list[float], results: list[list[dict]], _s: Scenario) -> None:
    rates = {r["metric"]["outcome"]: float(r["value"][1]) for r in results[0]}
    assert set(rates) == {"received", "processed", "dropped"} and min(rates.values()) > 0, rates
    assert rates["received"] >= rates["processed"]


def _status_codes(_values: list[float], results: list[list[dict]], _s: Scenario) -> None:
    statuses = {(r["metric"]["protocol"], r["metric"]["status"]) for r in results[0]}
    assert {("http", "200"), ("http", "415"), ("http", "400"), ("http", "422"), ("grpc", "OK")} <= statuses


PANEL_CHECKS: dict[str, Callable[..., None]] = {
    "Ready instances": _ready,
    "Scraped instances up": _ready,
    "Loaded models": _models,
    "Request rate by status": _status_codes,
    "Per-stage latency p95": _stages,
    "Per-stage latency mean": _stages,
    "Batch size": _batch,
    "Queue depth and in-flight requests": _queue,
    "Rejections by reason": _reasons,
    "Rejections in the time range": _reasons,
    "Stream frames per second": _stream_outcomes,
    "Connections closed by the service, by reason": _connections_closed,
}
RATE_UNITS = {"reqps", "ops", "fps", "short"}


@pytest.mark.parametrize("panel", dashboard_panels(), ids=lambda p: p["title"])
def test_dashboard_expression_returns_sane_data(scenario: Scenario, panel: dict) -> None:
    unit = panel["fieldConfig"]["defaults"]["unit"]
    results = []
    for target in panel["targets"]:
        result = scenario.prom.query(expand(target["expr"]), scenario.at)
        assert result, f"{panel['title']} {target['refId']}: no data for {expand(target['expr'])}"
        results.append(result)
    values = [float(s["value"][1]) for r in results for s in r]
    assert all(math.isfinite(v) for v in values), (panel["title"], values)
    if unit == "s":
        assert all(0 < v <= MAX_LATENCY_S for v in values), values
    elif unit == "percentunit":
        assert all(0 <= v <= 1 for v in values) and max(values) > 0, values
    elif unit in RATE_UNITS:
        assert all(v >= 0 for v in values) and max(values) > 0, values
    else:
        assert unit == "none" and all(v >= 0 for v in values), (unit, values)
    # Quantiles of one panel rise with q, series by series (p50 <= p95 <= p99).
    quantiles = [QUANTILE.search(t["expr"]) for t in panel["targets"]]
    if len(panel["targets"]) > 1 and all(quantiles):
        by_q = sorted(zip((float(q.group(1)) for q in quantiles), results, strict=True), key=lambda x: x[0])
        series = [{_labels(s): float(s["value"][1]) for s in r} for _, r in by_q]
        assert all(set(s) == set(series[0]) for s in series)
        for key in series[0]:
            ladder = [s[key] for s in series]
            assert ladder == sorted(ladder), (key, ladder)
    check = PANEL_CHECKS.get(panel["title"])
    if check:
        check(values, results, scenario)


def test_dashboard_covers_every_service_metric(scenario: Scenario) -> None:
    text = httpx.get(f"{scenario.service.url}/metrics", timeout=10).text
    exprs = " ".join(t["expr"] for p in dashboard_panels() for t in p["targets"])
    families = [f for f in text_string_to_metric_families(text)
                if f.name.startswith("grasp_") and not f.name.endswith(CREATED)]
    assert len(families) >= 8
    missing = [f.name for f in families if not any(s.name in exprs for s in f.samples)]
    assert not missing, f"metrics the dashboard does not show: {missing}"


def test_dashboard_shows_what_the_issue_asks_for() -> None:
    titles = {p["title"] for p in dashboard_panels()}
    assert {"Request rate by status", "Latency p50 / p95 / p99 (successful detections)", "Per-stage latency p95",
            "Batch size", "Queue depth and in-flight requests", "Rejections by reason", "Stream frames per second",
            "Dropped frames in the time range"} <= titles
    uids = {t["datasource"]["uid"] for p in dashboard_panels() for t in p["targets"]}
    provisioned = yaml.safe_load((REPO / "docker/grafana/provisioning/datasources/prometheus.yml").read_text())
    assert uids == {d["uid"] for d in provisioned["datasources"]}


def test_instance_variable_lists_the_service(scenario: Scenario) -> None:
    (var,) = load_dashboard()["templating"]["list"]
    metric, label = re.fullmatch(r"label_values\((\w+),\s*(\w+)\)", var["query"]["query"]).groups()
    r = httpx.get(f"{scenario.prom.url}/api/v1/label/{label}/values", params={"match[]": metric}, timeout=10)
    assert r.json()["data"] == [f"127.0.0.1:{scenario.service.http_port}"]


def test_alert_rules_evaluate_on_the_live_series(scenario: Scenario) -> None:
    groups = httpx.get(f"{scenario.prom.url}/api/v1/rules", timeout=10).json()["data"]["groups"]
    rules = [r for g in groups for r in g["rules"]]
    assert len(rules) == 5
    assert all(r["health"] == "ok" and not r.get("lastError") for r in rules), rules
    firing = {r["name"] for r in rules if r["state"] == "firing"}
    assert not firing & {"GraspDown", "GraspNotReady"}, firing
