# The paper's MuJoCo sweep as one Kubernetes object (KubeRay >= 1.5.1): KubeRay creates the cluster
# (the spec of raycluster.yaml), submits the sweep, and deletes the cluster when the job has finished.
#   kubectl apply -f cluster/kuberay/rayjob.yaml
#   kubectl get rayjob sami-ray-paper-mujoco            # JOB STATUS: RUNNING, then SUCCEEDED
#   kubectl port-forward svc/$(kubectl get rayjob sami-ray-paper-mujoco -o jsonpath='{.status.rayClusterName}')-head-svc 8265:8265
# The run directories and index.parquet stay on the sami-ray-runs volume after the cluster is gone.
# Resubmitting (delete, apply again) continues the sweep from its saved state on that volume.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: sami-ray-paper-mujoco
spec:
  # the image's copy of the repository (cluster/Dockerfile) holds the configs the sweep names
  entrypoint: cd /home/ray/sami-ray && sami-ray sweep --grid configs/sweeps/paper-mujoco.yaml --set log.root=/home/ray/runs
  shutdownAfterJobFinishes: true
  ttlSecondsAfterFinished: 600
  submissionMode: K8sJobMode
  rayClusterSpec:
    rayVersion: 2.61.0
    authOptions:
      mode: token
    headGroupSpec:
      serviceType: ClusterIP
      rayStartParams:
        num-cpus: '1'
        dashboard-host: 0.0.0.0
        disable-usage-stats: 'true'
      template:
        spec:
          containers:
          - name: ray-head
            image: REGISTRY/sami-ray:0.1.0
            resources:
              requests:
                cpu: '2'
                memory: 8Gi
              limits:
                cpu: '2'
                memory: 8Gi
            volumeMounts:
            - name: runs
              mountPath: /home/ray/runs
          volumes:
          - name: runs
            persistentVolumeClaim:
              claimName: sami-ray-runs
    workerGroupSpecs:
    - groupName: cpu-workers
      replicas: 2
      minReplicas: 0
      maxReplicas: 8
      rayStartParams:
        disable-usage-stats: 'true'
      template:
        spec:
          containers:
          - name: ray-worker
            image: REGISTRY/sami-ray:0.1.0
            resources:
              requests:
                cpu: '16'
                memory: 32Gi
              limits:
                cpu: '16'
                memory: 32Gi
            volumeMounts:
            - name: runs
              mountPath: /home/ray/runs
          volumes:
          - name: runs
            persistentVolumeClaim:
              claimName: sami-ray-runs
    - groupName: gpu-learner
      replicas: 1
      minReplicas: 0
      maxReplicas: 4
      rayStartParams:
        resources: '"{\"learner\": 1}"'
        disable-usage-stats: 'true'
      template:
        spec:
          containers:
          - name: ray-worker
            image: REGISTRY/sami-ray:0.1.0
            resources:
              requests:
                cpu: '8'
                memory: 32Gi
                nvidia.com/gpu: '1'
              limits:
                cpu: '8'
                memory: 32Gi
                nvidia.com/gpu: '1'
            volumeMounts:
            - name: runs
              mountPath: /home/ray/runs
          volumes:
          - name: runs
            persistentVolumeClaim:
              claimName: sami-ray-runs
