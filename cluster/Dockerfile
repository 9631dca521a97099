# The image the KubeRay manifests run: Ray's own image of the pinned Ray version, with sami-ray.
#   docker build -f cluster/Dockerfile -t REGISTRY/sami-ray:0.1.0 . && docker push REGISTRY/sami-ray:0.1.0
FROM rayproject/ray:2.61.0-py311
WORKDIR /home/ray/sami-ray
COPY --chown=ray:users . .
RUN pip install --no-cache-dir -e .
