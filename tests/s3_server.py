"""An S3-protocol server for tests: moto's server mode (its WSGI app, in its own process), on an address
the caller names, with one bucket made before it reports ready (a file it writes, so that the caller may
be in another network namespace): ``python tests/s3_server.py HOST PORT BUCKET READY_FILE``.

One rename makes it speak S3 as pyarrow's AWS SDK reads it: moto 5.2.1 answers CompleteMultipartUpload
with a ``CompleteMultipartUploadResponse`` element where S3 says ``CompleteMultipartUploadResult``, and
the SDK then reports the upload as failed (pyarrow writes every file as a multipart upload)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

KEYS = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_REGION": "us-east-1"}


class S3Compatible:
    def __init__(self, app):
        self.app = app

    def __call__(self, environ, start_response):
        answer = {}

        def keep(status, headers, exc_info=None):
            answer["status"], answer["headers"] = status, headers

        body = b"".join(self.app(environ, keep))
        headers = answer["headers"]
        if b"<CompleteMultipartUploadResponse" in body:
            body = body.replace(b"CompleteMultipartUploadResponse", b"CompleteMultipartUploadResult")
            headers = [(k, str(len(body)) if k.lower() == "content-length" else v) for k, v in headers]
        start_response(answer["status"], headers)
        return [body]


class S3Server:
    """The server on ``host:port`` with one bucket; ``env`` is what a client process needs (endpoint,
    test keys, no instance-metadata lookup), so that no client ever builds an endpoint of its own.
    ``popen`` starts it where the caller wants (another namespace's), given the command."""

    def __init__(self, host: str, port: int, bucket: str, work: Path, popen=subprocess.Popen):
        self.host, self.port, self.bucket = host, port, bucket
        self.endpoint = f"http://{host}:{port}"
        self.env = {**KEYS, "AWS_ENDPOINT_URL": self.endpoint, "AWS_EC2_METADATA_DISABLED": "true"}
        ready, log = work / f"s3-{port}.ready", work / f"s3-{port}.log"
        command = [sys.executable, str(Path(__file__).resolve()), host, str(port), bucket, str(ready)]
        self.proc = popen(command, stdout=log.open("w"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert self.proc.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
            time.sleep(0.1)

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=30)


def _make_bucket(endpoint: str, bucket: str) -> None:
    import boto3

    s3 = boto3.client(
        "s3",
        endpoint_url=endpoint,
        region_name=KEYS["AWS_REGION"],
        aws_access_key_id=KEYS["AWS_ACCESS_KEY_ID"],
        aws_secret_access_key=KEYS["AWS_SECRET_ACCESS_KEY"],
    )
    s3.create_bucket(Bucket=bucket)


def main(host: str, port: int, bucket: str, ready: Path) -> None:
    import threading

    from moto.moto_server.werkzeug_app import DomainDispatcherApplication, create_backend_app
    from werkzeug.serving import make_server

    server = make_server(host, port, S3Compatible(DomainDispatcherApplication(create_backend_app)), threaded=True)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    _make_bucket(f"http://{host}:{port}", bucket)
    ready.write_text("ready\n")
    threading.Event().wait()  # until terminated


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3], Path(sys.argv[4]))
