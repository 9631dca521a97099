# Ray cluster launcher, on-premises machines you can SSH into (the `local` provider).
#   ray up cluster/local.yaml      # ray start on the head and on every worker over SSH
#   ray dashboard cluster/local.yaml   # dashboard at http://127.0.0.1:8265 through an SSH tunnel
#   ray down cluster/local.yaml
# Put the GPU machine among worker_ips: Ray detects its GPU, and sweep files that give the learner
# {GPU: 1} place every learner there. The head binds its dashboard to 127.0.0.1; keep the machines on
# a private network (GCS 6379, Ray Client 10001 and the node ports must not face the internet).
cluster_name: sami-ray-local

provider:
  type: local
  head_ip: head.example.internal
  worker_ips: [cpu1.example.internal, cpu2.example.internal, gpu1.example.internal]

auth:
  ssh_user: sami
  ssh_private_key: ~/.ssh/id_ed25519

upscaling_speed: 1.0
idle_timeout_minutes: 5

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
