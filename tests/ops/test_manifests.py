"""deploy/k8s offline: schema-valid (kubernetes-validate's bundled schemas), selectors match, probes hit real routes.

The probe paths are requested, as kubelet asks them (HTTPS, certificate not verified, no token),
from a real service on loopback started with the manifest's TLS, mutual-TLS and token settings
(its Secret files made in the test): they must answer 200 once it is ready.  Ports must agree with
the service's defaults and the Dockerfile; the NetworkPolicy admits the robots and Prometheus only.
"""

from __future__ import annotations

import ssl
from pathlib import Path

import grpc
import httpx
import kubernetes_validate
import pytest
import yaml
from ops_testlib import REPO, SERVICE_ENV, ServiceProcess, camera_jpeg, service_process

from grasp_rpc.v1 import grasp_pb2, grasp_pb2_grpc
from service.settings import Settings
from tests.tls_testlib import Pki, make_pki

K8S = REPO / "deploy" / "k8s"
K8S_VERSION = "1.30.0"  # the schemas checked against (bundled with kubernetes-validate, no network)
EXPECTED_KINDS = {"Deployment", "Service", "HorizontalPodAutoscaler", "PodDisruptionBudget", "NetworkPolicy"}
NAME_LABEL = "app.kubernetes.io/name"
GRACE_MARGIN_S = 1  # the service's own listener-close time after draining
PROBES = ("startupProbe", "readinessProbe", "livenessProbe")


def documents() -> list[tuple[str, dict]]:
    docs = []
    for path in sorted(K8S.glob("*.yaml")):
        docs += [(path.name, d) for d in yaml.safe_load_all(path.read_text()) if d]
    return docs


def by_kind(kind: str) -> list[dict]:
    return [d for _, d in documents() if d["kind"] == kind]


def container() -> dict:
    (deployment,) = by_kind("Deployment")
    (c,) = deployment["spec"]["template"]["spec"]["containers"]
    return c


def test_kustomization_lists_every_manifest() -> None:
    (k,) = by_kind("Kustomization")
    files = {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    assert set(k["resources"]) == files


@pytest.mark.parametrize("name,doc", [d for d in documents() if d[1]["kind"] != "Kustomization"],
                         ids=lambda x: x if isinstance(x, str) else x["kind"] + "/" + x["metadata"]["name"])
def test_manifest_matches_the_kubernetes_schema(name: str, doc: dict) -> None:
    kubernetes_validate.validate(doc, K8S_VERSION, strict=True)


def test_kinds_and_selectors() -> None:
    kinds = {d["kind"] for _, d in documents()} - {"Kustomization"}
    assert kinds == EXPECTED_KINDS
    (deployment,) = by_kind("Deployment")
    pod_labels = deployment["spec"]["template"]["metadata"]["labels"]
    assert deployment["spec"]["selector"]["matchLabels"].items() <= pod_labels.items()
    for svc in by_kind("Service"):
        assert svc["spec"]["selector"].items() <= pod_labels.items(), svc["metadata"]["name"]
    for pdb in by_kind("PodDisruptionBudget"):
        assert pdb["spec"]["selector"]["matchLabels"].items() <= pod_labels.items()
    for policy in by_kind("NetworkPolicy"):
        assert policy["spec"]["podSelector"]["matchLabels"].items() <= pod_labels.items()
    for spread in deployment["spec"]["template"]["spec"]["topologySpreadConstraints"]:
        assert spread["labelSelector"]["matchLabels"].items() <= pod_labels.items()
    (hpa,) = by_kind("HorizontalPodAutoscaler")
    ref = hpa["spec"]["scaleTargetRef"]
    assert (ref["kind"], ref["name"]) == ("Deployment", deployment["metadata"]["name"])
    assert hpa["spec"]["minReplicas"] <= deployment["spec"]["replicas"] <= hpa["spec"]["maxReplicas"]


def test_ports_agree_with_the_service_and_the_dockerfile() -> None:
    c = container()
    ports = {p["name"]: p["containerPort"] for p in c["ports"]}
    env = {e["name"]: e["value"] for e in c.get("env", [])}
    settings = Settings()
    assert ports["http"] == int(env.get("GRASP_HTTP_PORT", settings.http_port))
    assert ports["grpc"] == int(env.get("GRASP_GRPC_PORT", settings.grpc_port))
    exposed = {int(p) for line in (REPO / "Dockerfile").read_text().splitlines() if line.startswith("EXPOSE")
               for p in line.split()[1:]}
    assert set(ports.values()) == exposed
    for svc in by_kind("Service"):
        for p in svc["spec"]["ports"]:
            assert p["targetPort"] in ports, (svc["metadata"]["name"], p)
            assert p["port"] == ports[p["targetPort"]]
    (headless,) = [s for s in by_kind("Service") if s["spec"].get("clusterIP") == "None"]
    assert [p["targetPort"] for p in headless["spec"]["ports"]] == ["grpc"]
    (deployment,) = by_kind("Deployment")
    annotations = deployment["spec"]["template"]["metadata"]["annotations"]
    assert int(annotations["prometheus.io/port"]) == ports["http"]


def test_env_names_are_service_settings() -> None:
    fields = set(Settings.model_fields)
    names = [e["name"] for e in container().get("env", [])]
    assert all(n.startswith("GRASP_") and n.removeprefix("GRASP_").lower() in fields for n in names), names
    assert int({e["name"]: e["value"] for e in container()["env"]}["GRASP_SESSIONS"]) == \
        int(float(container()["resources"]["limits"]["cpu"]))


def test_grace_period_covers_prestop_and_drain() -> None:
    (deployment,) = by_kind("Deployment")
    c = container()
    env = {e["name"]: e["value"] for e in c.get("env", [])}
    drain = float(env.get("GRASP_SHUTDOWN_GRACE_S", Settings().shutdown_grace_s))
    pre_stop = float(c["lifecycle"]["preStop"]["exec"]["command"][-1])
    assert deployment["spec"]["template"]["spec"]["terminationGracePeriodSeconds"] > pre_stop + drain + GRACE_MARGIN_S


def test_pod_runs_as_the_images_non_root_user() -> None:
    (deployment,) = by_kind("Deployment")
    sc = deployment["spec"]["template"]["spec"]["securityContext"]
    uid = next(line.split("=")[1] for line in (REPO / "Dockerfile").read_text().splitlines()
               if line.startswith("ARG UID="))
    assert sc["runAsNonRoot"] is True and sc["runAsUser"] == int(uid) != 0
    assert container()["securityContext"]["readOnlyRootFilesystem"] is True


def _env() -> dict[str, str]:
    return {e["name"]: e["value"] for e in container().get("env", [])}


def _mounts() -> dict[str, dict]:
    """mountPath -> the pod volume mounted there."""
    (deployment,) = by_kind("Deployment")
    volumes = {v["name"]: v for v in deployment["spec"]["template"]["spec"]["volumes"]}
    return {m["mountPath"]: {**volumes[m["name"]], "readOnly": m.get("readOnly", False)}
            for m in container()["volumeMounts"]}


def _secret_files() -> dict[str, tuple[str, str]]:
    """GRASP_*_FILE variable -> (Secret name, key) it reads, found through the volume mounts."""
    out = {}
    for name, value in _env().items():
        if not name.endswith("_FILE"):
            continue
        folder, key = value.rsplit("/", 1)
        volume = _mounts()[folder]
        assert "secret" in volume and volume["readOnly"], (name, volume)
        out[name] = (volume["secret"]["secretName"], key)
    return out


def test_certificates_and_tokens_come_from_mounted_secrets() -> None:
    files = _secret_files()
    assert set(files) == {"GRASP_TLS_CERT_FILE", "GRASP_TLS_KEY_FILE", "GRASP_GRPC_CLIENT_CA_FILE",
                          "GRASP_ACCESS_TOKENS_FILE"}
    assert files["GRASP_TLS_CERT_FILE"] == ("grasp-tls", "tls.crt")  # kubectl create secret tls
    assert files["GRASP_TLS_KEY_FILE"] == ("grasp-tls", "tls.key")
    (deployment,) = by_kind("Deployment")
    pod = deployment["spec"]["template"]["spec"]
    for volume in pod["volumes"]:
        if "secret" in volume:  # readable by the service's group only
            assert volume["secret"]["defaultMode"] == 0o440 and pod["securityContext"]["fsGroup"] == 10001
    assert _env().get("GRASP_ACCESS_TOKENS") is None  # a token never sits in the manifest itself
    documented = (REPO / "docs" / "SERVICE.md").read_text() + (K8S / "deployment.yaml").read_text()
    for secret in {s for s, _ in files.values()}:
        assert "kubectl create secret" in documented and secret in documented, secret


def test_network_policy_admits_robots_and_prometheus_only() -> None:
    (policy,) = by_kind("NetworkPolicy")
    spec = policy["spec"]
    assert spec["policyTypes"] == ["Ingress"]
    ports = {p["name"] for p in container()["ports"]}
    rules = spec["ingress"]
    assert rules and all(rule.get("from") for rule in rules), "a rule without 'from' admits everyone"
    admitted: dict[str, set[str]] = {}
    for rule in rules:
        rule_ports = {p["port"] for p in rule["ports"]}
        assert rule_ports <= ports
        for peer in rule["from"]:
            labels = {**peer.get("podSelector", {}).get("matchLabels", {}),
                      **peer.get("namespaceSelector", {}).get("matchLabels", {})}
            assert labels or "ipBlock" in peer, f"{peer} matches every pod"
            who = ("prometheus" if labels.get("app.kubernetes.io/name") == "prometheus" else "robot")
            admitted.setdefault(who, set()).update(rule_ports)
    assert admitted == {"robot": {"grpc", "http"}, "prometheus": {"http"}}


@pytest.fixture(scope="module")
def manifest_service(ops_models_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    """The service with the manifest's security settings, its Secret files written from a throwaway CA."""
    pki = make_pki(tmp_path_factory.mktemp("k8s-pki"))
    secrets = tmp_path_factory.mktemp("k8s-secrets")
    (secrets / "tokens").write_text(pki.tokens[0] + "\n")
    content = {("grasp-tls", "tls.crt"): pki.server_cert, ("grasp-tls", "tls.key"): pki.server_key,
               ("grasp-client-ca", "ca.crt"): pki.ca, ("grasp-tokens", "tokens"): secrets / "tokens"}
    env = {**SERVICE_ENV, **{name: str(content[ref]) for name, ref in _secret_files().items()}}
    with service_process(ops_models_dir, tmp_path_factory.mktemp("k8s-service") / "service.log", env) as svc:
        yield svc, pki
    assert svc.process.proc.returncode == 0, svc.process.log_tail()


def test_probes_hit_real_routes_of_a_running_service(manifest_service: tuple[ServiceProcess, Pki]) -> None:
    svc, pki = manifest_service
    c = container()
    ports = {p["name"]: p["containerPort"] for p in c["ports"]}
    paths = set()
    for probe in PROBES:
        get = c[probe]["httpGet"]
        assert ports[get["port"]] == Settings().http_port, probe  # the port the HTTP server listens on
        assert get.get("scheme") == "HTTPS", probe  # the service speaks TLS (GRASP_TLS_CERT_FILE)
        paths.add(get["path"])
    assert {c["readinessProbe"]["httpGet"]["path"], c["livenessProbe"]["httpGet"]["path"]} == \
        {"/v2/health/ready", "/v2/health/live"}
    assert svc.url.startswith("https://")
    for path in sorted(paths):
        r = httpx.get(f"{svc.url}{path}", timeout=10, verify=False)  # as kubelet asks: no token, no CA
        assert r.status_code == 200, (path, r.status_code, r.text)
    missing = httpx.get(f"{svc.url}/v2/health/nonexistent", timeout=10, verify=False)
    assert missing.status_code == 404  # the check above can fail
    (deployment,) = by_kind("Deployment")
    annotations = deployment["spec"]["template"]["metadata"]["annotations"]
    assert annotations["prometheus.io/scheme"] == "https"
    assert httpx.get(f"{svc.url}{annotations['prometheus.io/path']}", timeout=10, verify=False).status_code == 200
    # ... while the API itself is closed: no token, no answer; no client certificate, no gRPC
    jpeg = {"content": camera_jpeg(), "headers": {"content-type": "image/jpeg"}}
    assert httpx.post(f"{svc.url}/grasps", timeout=10, verify=False, **jpeg).status_code == 401
    headers = {**jpeg["headers"], "authorization": f"Bearer {pki.tokens[0]}"}
    verified = ssl.create_default_context(cafile=pki.ca)
    ok = httpx.post(f"{svc.url}/grasps", timeout=10, verify=verified, content=jpeg["content"], headers=headers)
    assert ok.status_code == 200, ok.text
    with grpc.secure_channel(svc.grpc_target, grpc.ssl_channel_credentials(pki.ca.read_bytes())) as channel:
        with pytest.raises(grpc.RpcError) as err:
            grasp_pb2_grpc.GraspDetectorStub(channel).Detect(grasp_pb2.Frame(image=jpeg["content"]), timeout=10,
                                                             metadata=(("authorization", headers["authorization"]),))
        assert err.value.code() is grpc.StatusCode.UNAVAILABLE  # mutual TLS: the handshake needs a client cert


def test_docs_name_the_grpc_balancing_choice() -> None:
    text = (K8S / "service.yaml").read_text() + Path(REPO / "docs" / "OPERATIONS.md").read_text()
    assert "headless" in text and "L7" in text and "round_robin" in text
