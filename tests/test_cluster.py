"""The cluster definitions: both launcher YAMLs pass Ray's own validator; the KubeRay manifests parse and
have what the sweeps rely on, and expose no port publicly."""

import copy
from pathlib import Path

import pytest
import yaml

CLUSTER = Path(__file__).resolve().parents[1] / "cluster"


@pytest.mark.parametrize("name", ["aws.yaml", "local.yaml"])
def test_launcher_configs_pass_rays_validator(name):
    from ray.autoscaler._private.util import validate_config

    config = yaml.safe_load((CLUSTER / name).read_text())
    validate_config(config)
    assert "~/.ray/auth_token" in config["file_mounts"]  # every node gets the cluster's token
    for cmd in config["head_start_ray_commands"]:
        if "ray start" in cmd:
            assert "--dashboard-host=127.0.0.1" in cmd
    broken = copy.deepcopy(config)
    broken["provider"]["no_such_field"] = 1
    broken["no_such_key"] = 1
    with pytest.raises(Exception):
        validate_config(broken)  # the validator does reject what it does not know


def test_the_cloud_launcher_has_cpu_workers_and_a_gpu_learner_node_type():
    types = yaml.safe_load((CLUSTER / "aws.yaml").read_text())["available_node_types"]
    assert types["gpu_learner"]["resources"]["GPU"] == 1 and types["gpu_learner"]["resources"]["learner"] == 1
    assert "GPU" not in types["cpu_worker"]["resources"] and types["cpu_worker"]["max_workers"] >= 1


def _cluster_specs():
    rc = yaml.safe_load((CLUSTER / "kuberay" / "raycluster.yaml").read_text())
    job = yaml.safe_load((CLUSTER / "kuberay" / "rayjob.yaml").read_text())
    return rc, job


def test_kuberay_manifests_have_the_fields_we_rely_on():
    import ray

    rc, job = _cluster_specs()
    assert (rc["apiVersion"], rc["kind"]) == ("ray.io/v1", "RayCluster")
    assert (job["apiVersion"], job["kind"]) == ("ray.io/v1", "RayJob")
    assert "sami-ray sweep" in job["spec"]["entrypoint"] and job["spec"]["shutdownAfterJobFinishes"] is True
    for spec in (rc["spec"], job["spec"]["rayClusterSpec"]):
        assert spec["rayVersion"] == ray.__version__
        assert spec["headGroupSpec"]["serviceType"] == "ClusterIP" and spec["authOptions"]["mode"] == "token"
        groups = {g["groupName"]: g for g in spec["workerGroupSpecs"]}
        assert set(groups) == {"cpu-workers", "gpu-learner"}
        learner = groups["gpu-learner"]
        limits = learner["template"]["spec"]["containers"][0]["resources"]["limits"]
        assert limits["nvidia.com/gpu"] == "1" and '\\"learner\\": 1' in learner["rayStartParams"]["resources"]
        pods = [spec["headGroupSpec"]["template"]] + [g["template"] for g in groups.values()]
        for pod in pods:
            container = pod["spec"]["containers"][0]
            assert container["image"].endswith(":0.1.0")
            assert not any("hostPort" in p for p in container.get("ports", []))
            assert any(m["mountPath"] == "/home/ray/runs" for m in container["volumeMounts"])
            assert not pod["spec"].get("hostNetwork", False)


def test_no_manifest_exposes_a_port_publicly():
    text = "\n".join(p.read_text() for p in (CLUSTER / "kuberay").glob("*.yaml"))
    for public in ("NodePort", "LoadBalancer", "kind: Ingress", "hostPort", "hostNetwork: true"):
        assert public not in text
