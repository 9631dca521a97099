# A long-lived Ray cluster on Kubernetes (KubeRay >= 1.5.1): head, CPU rollout workers, one GPU learner.
#   kubectl apply -f cluster/kuberay/raycluster.yaml
#   kubectl port-forward svc/sami-ray-head-svc 8265:8265     # dashboard and Jobs API on 127.0.0.1
#   ray job submit --address http://127.0.0.1:8265 -- sami-ray sweep --grid configs/sweeps/paper-mujoco.yaml --address auto
# The head service is ClusterIP: dashboard (8265), GCS (6379) and Ray Client (10001) are reachable
# only inside the cluster network. Run directories go to the shared volume sami-ray-runs
# (ReadWriteMany), mounted at /home/ray/runs on every pod.
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: sami-ray
spec:
  rayVersion: "2.61.0"
  # Ray's token authentication: KubeRay (>= 1.5.1) makes one token, a Secret, for every pod.
  authOptions:
    mode: token
  headGroupSpec:
    serviceType: ClusterIP
    rayStartParams:
      num-cpus: "1"            # the sweep driver only; trials run on the worker groups
      dashboard-host: "0.0.0.0" # the pod's address, reached through the ClusterIP service only
      disable-usage-stats: "true"
    template:
      spec:
        containers:
          - name: ray-head
            image: REGISTRY/sami-ray:0.1.0
            resources:
              requests: {cpu: "2", memory: 8Gi}
              limits: {cpu: "2", memory: 8Gi}
            volumeMounts:
              - {name: runs, mountPath: /home/ray/runs}
        volumes:
          - name: runs
            persistentVolumeClaim: {claimName: sami-ray-runs}
  workerGroupSpecs:
    - groupName: cpu-workers
      replicas: 2
      minReplicas: 0
      maxReplicas: 8
      rayStartParams:
        disable-usage-stats: "true"
      template:
        spec:
          containers:
            - name: ray-worker
              image: REGISTRY/sami-ray:0.1.0
              resources:
                requests: {cpu: "16", memory: 32Gi}
                limits: {cpu: "16", memory: 32Gi}
              volumeMounts:
                - {name: runs, mountPath: /home/ray/runs}
          volumes:
            - name: runs
              persistentVolumeClaim: {claimName: sami-ray-runs}
    - groupName: gpu-learner
      replicas: 1
      minReplicas: 0
      maxReplicas: 4
      rayStartParams:
        resources: '"{\"learner\": 1}"'
        disable-usage-stats: "true"
      template:
        spec:
          containers:
            - name: ray-worker
              image: REGISTRY/sami-ray:0.1.0
              resources:
                requests: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
                limits: {cpu: "8", memory: 32Gi, nvidia.com/gpu: "1"}
              volumeMounts:
                - {name: runs, mountPath: /home/ray/runs}
          volumes:
            - name: runs
              persistentVolumeClaim: {claimName: sami-ray-runs}
