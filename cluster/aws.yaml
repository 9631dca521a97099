# Ray cluster launcher, AWS: CPU rollout-worker nodes and one GPU learner node type.
#   ray up cluster/aws.yaml            # start (or update) the cluster
#   ray dashboard cluster/aws.yaml     # dashboard at http://127.0.0.1:8265 through an SSH tunnel
#   ray down cluster/aws.yaml
# Nothing is opened to the internet but SSH: the dashboard (8265), GCS (6379) and Ray Client (10001)
# ports are reachable only inside the cluster's security group; the head binds its dashboard to
# 127.0.0.1 and is reached through `ray dashboard` (SSH) or `ssh -L 8265:127.0.0.1:8265`.
cluster_name: sami-ray
max_workers: 9
upscaling_speed: 1.0
idle_timeout_minutes: 10

provider:
  type: aws
  region: us-west-2
  availability_zone: us-west-2a,us-west-2b
  cache_stopped_nodes: false

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    # The sweep driver (Tune) and trial drivers; no rollouts here.
    resources: {CPU: 4}
    node_config:
      InstanceType: m6i.xlarge
      ImageId: ami-0a2363a9cff180a64   # Ubuntu 22.04 (us-west-2); any image with Python 3.11
  cpu_worker:
    # Rollout workers and replay actors: 16 CPUs each.
    min_workers: 0
    max_workers: 8
    resources: {CPU: 16}
    node_config:
      InstanceType: c6i.4xlarge
      ImageId: ami-0a2363a9cff180a64
  gpu_learner:
    # One learner per GPU; `learner: 1` lets a sweep file ask for this node type by name.
    min_workers: 0
    max_workers: 1
    resources: {CPU: 8, GPU: 1, learner: 1}
    node_config:
      InstanceType: g5.2xlarge
      ImageId: ami-0a2363a9cff180a64

head_node_type: head

# Ray's token authentication (on by default in Ray 2.61): every node gets this machine's token
# (`ray get-auth-token --generate` writes it once).
file_mounts:
  ~/sami-ray: .
  ~/.ray/auth_token: ~/.ray/auth_token
cluster_synced_files: []
file_mounts_sync_continuously: false
rsync_exclude: ["runs/", ".venv/", "**/__pycache__"]
rsync_filter: [".gitignore"]

initialization_commands: []
setup_commands:
  - sudo apt-get update -y && sudo apt-get install -y python3.11 python3.11-venv
  - test -d ~/venv || python3.11 -m venv ~/venv
  - . ~/venv/bin/activate && pip install -q -e ~/sami-ray
head_setup_commands: []
worker_setup_commands: []

head_start_ray_commands:
  - . ~/venv/bin/activate && ray stop
  - . ~/venv/bin/activate && ray start --head --port=6379 --dashboard-host=127.0.0.1 --disable-usage-stats --autoscaling-config=~/ray_bootstrap_config.yaml
worker_start_ray_commands:
  - . ~/venv/bin/activate && ray stop
  - . ~/venv/bin/activate && ray start --address=$RAY_HEAD_IP:6379 --disable-usage-stats
