"""What ``mv-bench run --storage`` costs a job: the same training job run by the local
backend twice in this process's run, once as today (paths on this disk) and once staged
(its dataset downloaded from storage into a node-local folder, its train folder, policy
copy, log and record uploaded), against an S3 endpoint.

    python benchmarks/storage_overhead.py [--storage s3://BUCKET/PREFIX] [--demos 20] [--epochs 40] [--dataset H5]

Without ``--storage`` a moto S3 server is started on localhost for the run (and killed
at its end; ``pip install moto[server]``); with it, the credentials and endpoint come
from the environment (``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``,
``AWS_ENDPOINT_URL``).

The job is ``configs/suites/quick.json``'s training (``bc_quick.json``, batch 32, 40
epochs, one member) of Door in multiview on ``--demos`` expert demos, collected first
(not timed against anything; its upload to storage is what a staged collect job adds).
Printed: each run's wall time (the job process, imports included), the staged run's
transfer seconds and bytes (the record's ``staging`` field: download of the dataset,
upload of every output and the log; the record's own upload is one small PUT), and the
ratio transfer seconds / the local job's wall time, the overhead per job; the target is
below 5%. The difference of the two wall times is printed too; on a shared machine it
mostly measures the other work. The dataset's transfer grows with the demos as the
training does, so at fewer demos than the quick suite's 100 the ratio is the same for
that part and overstates the fixed part (the checkpoint, the connection).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def moto_server():
    """(process, endpoint) of a moto S3 server on a free localhost port with a bucket
    ``bench``."""
    import boto3

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-p", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if time.time() > deadline or proc.poll() is not None:
                proc.kill()
                raise SystemExit("storage_overhead: moto's server did not start")
            time.sleep(0.2)
    endpoint = f"http://127.0.0.1:{port}"
    boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1", aws_access_key_id="k",
                 aws_secret_access_key="s").create_bucket(Bucket="bench")
    return proc, endpoint


def run_job(backend, job) -> float:
    start = time.perf_counter()
    backend.submit(job).result()
    return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--storage", default=None, help="storage URI (default: a moto S3 server started here)")
    parser.add_argument("--demos", type=int, default=20, help="expert demos to train on (quick suite: 100)")
    parser.add_argument("--epochs", type=int, default=40, help="training epochs (quick suite: 40)")
    parser.add_argument("--dataset", default=None,
                        help="an earlier collection of this job (door/multiview, --demos demos, seed 0, DART 0.1) "
                             "to train on instead of collecting one")
    args = parser.parse_args(argv)

    import mv_bench  # noqa: F401
    from mv_bench.harness import records, staging, storage
    from mv_bench.harness.backends import LocalBackend
    from mv_bench.harness.jobs import Paths, execute
    from mv_bench.harness.suite import expand, load_suite

    moto = None
    if args.storage is None:
        moto, endpoint = moto_server()
        os.environ.update(AWS_ENDPOINT_URL=endpoint, AWS_ACCESS_KEY_ID="bench-key", AWS_SECRET_ACCESS_KEY="bench-secret")
        uri = "s3://bench/storage-overhead"
    else:
        uri = args.storage
    try:
        with tempfile.TemporaryDirectory(prefix="mv-bench-storage-overhead-") as base:
            suite = load_suite(os.path.join(ROOT, "configs", "suites", "quick.json"),
                               ['views=["multiview"]', f"demo_counts=[{args.demos}]", "ood=null",
                                f'train.overrides={{"train": {{"num_epochs": {args.epochs}, "batch_size": 32}}}}'])
            collect, train = expand(suite)[:2]
            local = Paths(suite=suite.name, work=os.path.join(base, "local", "work"),
                          results=os.path.join(base, "local", "results"))
            staged = Paths(suite=suite.name, work=os.path.join(base, "staged", "work"),
                           results=os.path.join(base, "staged", "results"))
            os.environ["MV_BENCH_LOCAL_WORK"] = os.path.join(base, "node")
            dataset = local.dataset(collect.task, collect.params["view"])
            start = time.perf_counter()
            if args.dataset:
                os.makedirs(os.path.dirname(dataset), exist_ok=True)
                shutil.copyfile(args.dataset, dataset)
            else:
                print(f"storage_overhead: collecting {args.demos} demos of door/multiview", flush=True)
                execute(collect, local, progress=False)
            collect_s = time.perf_counter() - start
            store = storage.open_storage(uri)
            start = time.perf_counter()
            size = store.put_file(dataset, staging.artifact_key(collect, local))
            upload_s = time.perf_counter() - start
            staging.upload_inputs(store, [train])
            print(f"storage_overhead: training ({args.epochs} epochs) on the local backend, then staged", flush=True)
            local_s = run_job(LocalBackend(local, False, 1, []), train)
            staged_s = run_job(LocalBackend(staged, False, 1, [], storage=uri), train)
            record = records.read_record(staged.record(train))
            moved = record["staging"]
            transfer_s = moved["in_s"] + moved["out_s"]
            result = {"storage": storage.public_uri(uri), "demos": args.demos, "epochs": args.epochs,
                      "dataset_mb": round(size / 1e6, 2), "collect_s": round(collect_s, 1),
                      "collect_upload_s": round(upload_s, 3), "train_local_s": round(local_s, 1),
                      "train_staged_s": round(staged_s, 1), "staging": moved,
                      "overhead_ratio": round(transfer_s / local_s, 5),
                      "wall_difference_ratio": round((staged_s - local_s) / local_s, 4)}
            print(f"collect: {'(given) ' if args.dataset else ''}{collect_s:.1f} s; its dataset ({size / 1e6:.1f} MB) "
                  f"uploads in {upload_s:.2f} s" + ("" if args.dataset else f" ({upload_s / collect_s:.2%} of the "
                                                                              "collection)"))
            print(f"train, local backend: {local_s:.1f} s; staged: {staged_s:.1f} s, of which transfers "
                  f"{transfer_s:.2f} s (in {moved['in_s']:.2f} s, {moved['bytes_in'] / 1e6:.1f} MB; out "
                  f"{moved['out_s']:.2f} s, {moved['bytes_out'] / 1e6:.1f} MB)")
            print(f"staging overhead per training job: {transfer_s / local_s:.2%} of its wall time (target < 5%); "
                  f"wall-time difference {(staged_s - local_s) / local_s:+.1%}")
            print(json.dumps(result))
    finally:
        if moto is not None:
            moto.kill()
            moto.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
