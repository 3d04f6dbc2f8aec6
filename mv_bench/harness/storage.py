"""A run's storage: the filesystem under ``mv-bench run --storage URI``, where a run keeps
everything its jobs pass on, so that jobs can run on nodes that share no disk.

``URI`` is anything :func:`pyarrow.fs.FileSystem.from_uri` opens: ``s3://bucket/prefix``,
``gs://bucket/prefix``, ``file:///mnt/nfs/runs``. :class:`Storage` reads and writes files
under it by key (a path relative to the URI); every file goes up to a temporary key beside
its own (``<key>.<random>.tmp``) and is then moved into place, so a reader sees no
half-written file. What a run keeps where, and how a job is staged through it:
:mod:`mv_bench.harness.staging`.

Credentials come from the store's usual environment variables (for S3:
``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``, ``AWS_SESSION_TOKEN``,
``AWS_DEFAULT_REGION``; ``AWS_ENDPOINT_URL`` for S3-compatible stores such as MinIO) or the
node's role, and are never written anywhere. Every failure to reach or use the store is a
:class:`StorageError` with a one-line message.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import urllib.parse
import uuid

#: the URI schemes a storage may have
SCHEMES = ("s3", "gs", "gcs", "file", "hdfs", "viewfs")


class StorageError(Exception):
    """A storage that cannot be opened or used (one-line message)."""


def is_uri(text) -> bool:
    """Whether ``text`` names a storage (``scheme://...``) rather than a local path."""
    return isinstance(text, str) and "://" in text


def public_uri(uri: str) -> str:
    """``uri`` without user information (``user:secret@``) and query string: what records
    and messages may show."""
    parts = urllib.parse.urlsplit(uri)
    host = parts.hostname or ""
    if parts.port:
        host += f":{parts.port}"
    return urllib.parse.urlunsplit((parts.scheme, host, parts.path, "", ""))


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text[:300] if text else type(err).__name__


class Storage:
    """A storage root: ``uri`` (shown in messages and records, see :func:`public_uri`),
    keys are ``/``-separated paths below it (``results/runs/quick/eval/....json``)."""

    def __init__(self, uri: str):
        import pyarrow.fs as pafs

        self.uri = uri.rstrip("/")
        self.public = public_uri(self.uri)
        scheme = urllib.parse.urlsplit(self.uri).scheme.lower()
        if scheme not in SCHEMES:
            raise StorageError(f"storage {self.public}: unknown scheme {scheme + '://' if scheme else '(none)'}; "
                               f"use one of {', '.join(s + '://' for s in SCHEMES)}")
        self.scheme = scheme
        if urllib.parse.urlsplit(self.uri).username:
            raise StorageError(f"storage {self.public}: the URI holds credentials; put them in the environment "
                               f"(AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY) instead")
        try:
            if scheme == "s3":
                self.fs, self.root = self._s3(pafs)
            else:
                self.fs, self.root = pafs.FileSystem.from_uri(self.uri)
        except Exception as err:  # noqa: BLE001  (pyarrow raises ArrowInvalid, OSError, ...)
            raise StorageError(f"storage {self.public}: cannot open it ({_one_line(err)})") from None
        self.root = self.root.rstrip("/")
        self.local = isinstance(self.fs, pafs.LocalFileSystem)

    def _s3(self, pafs):
        """An S3 file system for ``s3://bucket/prefix``; ``AWS_ENDPOINT_URL`` (an
        S3-compatible store) and ``AWS_DEFAULT_REGION`` are read here, the keys by the
        AWS SDK from the environment or the node's role."""
        parts = urllib.parse.urlsplit(self.uri)
        query = dict(urllib.parse.parse_qsl(parts.query))
        endpoint = query.get("endpoint_override") or os.environ.get("AWS_ENDPOINT_URL_S3") \
            or os.environ.get("AWS_ENDPOINT_URL")
        kwargs = {"region": query.get("region") or os.environ.get("AWS_DEFAULT_REGION")
                  or os.environ.get("AWS_REGION") or "us-east-1",
                  "connect_timeout": 10, "request_timeout": 60,
                  "retry_strategy": pafs.AwsStandardS3RetryStrategy(max_attempts=3)}
        if endpoint:
            split = urllib.parse.urlsplit(endpoint if "://" in endpoint else "https://" + endpoint)
            kwargs["endpoint_override"] = split.netloc
            kwargs["scheme"] = split.scheme or "https"
        bucket = parts.hostname or ""
        if not bucket:
            raise StorageError(f"storage {self.public}: no bucket (s3://BUCKET/PREFIX)")
        return pafs.S3FileSystem(**kwargs), f"{bucket}/{parts.path.strip('/')}"

    # ----------------------------------------------------------------------------------
    def path(self, key: str) -> str:
        """The file system path of ``key``."""
        return f"{self.root}/{key.strip('/')}" if key.strip("/") else self.root

    def url(self, key: str) -> str:
        """The public URI of ``key`` (for records and messages)."""
        return f"{self.public}/{key.strip('/')}"

    @contextlib.contextmanager
    def _errors(self, what: str):
        try:
            yield
        except StorageError:
            raise
        except Exception as err:  # noqa: BLE001  (pyarrow's OSError / ArrowException)
            raise StorageError(f"storage {self.public}: cannot {what} ({_one_line(err)})") from None

    def _credentials_hint(self) -> str:
        """For S3 with no credentials in sight (environment, profile, config files): what
        to set."""
        if self.scheme != "s3" or any(os.environ.get(k) for k in (
                "AWS_ACCESS_KEY_ID", "AWS_PROFILE", "AWS_WEB_IDENTITY_TOKEN_FILE", "AWS_CONTAINER_CREDENTIALS_FULL_URI",
                "AWS_CONTAINER_CREDENTIALS_RELATIVE_URI")) or os.path.exists(os.path.expanduser("~/.aws/credentials")):
            return ""
        return "; no S3 credentials found: set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, or give the node a role"

    def check(self, create: bool = True) -> None:
        """Reach the store (look up its bucket and list the root); a local folder is made
        where ``create``."""
        try:
            self._check(create)
        except StorageError as err:
            raise StorageError(f"{err}{self._credentials_hint()}") from None

    def _check(self, create: bool) -> None:
        import pyarrow.fs as pafs

        with self._errors("reach it"):
            if self.local and create:
                self.fs.create_dir(self.root, recursive=True)
            info = self.fs.get_file_info(self.root)
            if self.local and info.type != pafs.FileType.Directory:
                raise StorageError(f"storage {self.public}: not a folder")
            if not self.local:  # the bucket's info proves the endpoint, the credentials and the bucket
                bucket = self.root.split("/")[0]
                if self.fs.get_file_info(bucket).type == pafs.FileType.NotFound:
                    raise StorageError(f"storage {self.public}: no bucket {bucket} there")
                self.fs.get_file_info(pafs.FileSelector(self.root, allow_not_found=True, recursive=False))

    def exists(self, key: str) -> bool:
        import pyarrow.fs as pafs

        with self._errors(f"look up {key}"):
            return self.fs.get_file_info(self.path(key)).type == pafs.FileType.File

    def list(self, prefix: str, suffix: str = "") -> list:
        """The keys of the files under ``prefix`` ending in ``suffix`` (temporary files
        left out), sorted."""
        import pyarrow.fs as pafs

        base = self.path(prefix)
        with self._errors(f"list {prefix}"):
            infos = self.fs.get_file_info(pafs.FileSelector(base, allow_not_found=True, recursive=True))
        keys = []
        for info in infos:
            if info.type == pafs.FileType.File and info.path.endswith(suffix) and not info.path.endswith(".tmp"):
                keys.append(info.path[len(self.root) + 1:])
        return sorted(keys)

    def read_bytes(self, key: str) -> bytes:
        with self._errors(f"read {key}"):
            with self.fs.open_input_stream(self.path(key)) as f:
                return f.read()

    def _put(self, key: str, write) -> None:
        """``write(stream)`` to a temporary key beside ``key``, then move it into place."""
        target = self.path(key)
        parent = target.rpartition("/")[0]
        tmp = f"{target}.{uuid.uuid4().hex[:12]}.tmp"
        with self._errors(f"write {key}"):
            if self.local:
                self.fs.create_dir(parent, recursive=True)
            try:
                with self.fs.open_output_stream(tmp) as out:
                    write(out)
                self.fs.move(tmp, target)
            except BaseException:
                with contextlib.suppress(Exception):
                    self.fs.delete_file(tmp)
                raise

    def write_bytes(self, key: str, data: bytes) -> None:
        self._put(key, lambda out: out.write(data))

    def put_file(self, local: str, key: str) -> int:
        """Upload the file ``local`` to ``key``; returns its size in bytes."""
        def write(out):
            with open(local, "rb") as f:
                shutil.copyfileobj(f, out, 8 << 20)
        self._put(key, write)
        return os.path.getsize(local)

    def get_file(self, key: str, local: str) -> int:
        """Download ``key`` to the file ``local`` (written beside it, then renamed);
        returns its size in bytes."""
        os.makedirs(os.path.dirname(os.path.abspath(local)), exist_ok=True)
        tmp = f"{local}.{uuid.uuid4().hex[:12]}.tmp"
        with self._errors(f"read {key}"):
            try:
                with self.fs.open_input_stream(self.path(key)) as f, open(tmp, "wb") as out:
                    shutil.copyfileobj(f, out, 8 << 20)
                os.replace(tmp, local)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        return os.path.getsize(local)

    def delete(self, key: str) -> None:
        with self._errors(f"delete {key}"):
            with contextlib.suppress(FileNotFoundError):
                self.fs.delete_file(self.path(key))


def open_storage(uri: str, create: bool = True) -> Storage:
    """The storage at ``uri``, checked to be reachable (:class:`StorageError` if not); a
    local folder is made if missing where ``create``."""
    store = Storage(uri)
    store.check(create)
    return store
