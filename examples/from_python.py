"""granflux from Python: the README's recipe ("From Python"), run by
tests/python.rs so it cannot rot.

    python examples/from_python.py TABLES_DIR [COORDINATOR_URL]

TABLES_DIR holds points.parquet and extrapolations.parquet, e.g. from

    granflux pull 1 --data granflux-data --table points --table extrapolations --out 'TABLES_DIR/{table}.parquet'

COORDINATOR_URL (default $GRANFLUX_COORDINATOR) is a running coordinator
(`granflux coordinator --data granflux-data`); its stubs are generated here
from the shipped proto with grpcio-tools. Needs: pip install pyarrow polars
duckdb grpcio grpcio-tools grpcio-reflection. Prints one `name: value` line
per result.
"""

import os
import pathlib
import sys
import tempfile

import duckdb
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

tables = pathlib.Path(sys.argv[1])
url = sys.argv[2] if len(sys.argv) > 2 else os.environ.get("GRANFLUX_COORDINATOR", "http://127.0.0.1:7070")
points_file = tables / "points.parquet"

# pyarrow: the table, and the granflux.* key-value metadata of the file.
points = pq.read_table(points_file)
footer = pq.read_metadata(points_file).metadata or {}
print("pyarrow points:", points.num_rows)
print("pyarrow schema_version:", footer[b"granflux.schema_version"].decode())
# The same granflux.* keys in the Arrow schema pyarrow embeds (what
# pandas and polars see), and no unsigned integer column (pandas would wrap
# `n - 600` around 2**64) and a boolean flag.
embedded = points.schema.metadata or {}
print("pyarrow schema metadata:", ",".join(k for k in ["granflux.schema_version", "granflux.version", "granflux.git_revision", "granflux.analysis_settings", "granflux.sweep_file"] if f"{k}".encode() in embedded))
print("pyarrow unsigned columns:", len([f.name for f in points.schema if pa.types.is_unsigned_integer(f.type)]))
print("pyarrow near_critical:", points.schema.field("near_critical").type)
print("pyarrow n description:", (points.schema.field("n").metadata or {}).get(b"description", b"").decode())
print("pyarrow columns:", ",".join(c for c in ["engine", "alpha", "n", "nu_tilde", "nu_tilde_err", "c", "c_err"] if c in points.column_names))

# polars: the same file, filtered and sorted.
df = pl.read_parquet(points_file)
md = df.filter(pl.col("engine") == "md").sort("n").select(["alpha", "n", "nu_tilde", "nu_tilde_err", "nu_tilde_theory"])
print("polars md points:", md.height)
print("polars first n:", md["n"][0])
# c and nu_tilde are the sweep's route (the column estimator names it): the c that `run` and `results` print.
c200 = df.filter((pl.col("engine") == "md") & (pl.col("n") == 200)).select(["c", "c_err"]).row(0)
print("polars c at n=200:", f"{c200[0]:.4f}+-{c200[1]:.4f}")

# DuckDB: SQL straight over the Parquet files.
rows = duckdb.sql(
    f"SELECT engine, alpha, n, nu_tilde FROM '{points_file}' WHERE nu_tilde IS NOT NULL ORDER BY engine, n"
).fetchall()
print("duckdb analysed points:", len(rows))
groups = duckdb.sql(f"SELECT count(*) FROM '{tables / 'extrapolations.parquet'}' WHERE c_inf IS NOT NULL").fetchall()[0][0]
print("duckdb extrapolations with c_inf:", groups)

# gRPC: stubs generated from the shipped proto, then the Sweeps service.
import grpc
from grpc_tools import protoc

repo = pathlib.Path(__file__).resolve().parent.parent
proto_root = repo / "proto" / "proto"
out = tempfile.mkdtemp(prefix="granflux-stubs-")
code = protoc.main([
    "grpc_tools.protoc",
    f"-I{proto_root}",
    f"--python_out={out}",
    f"--grpc_python_out={out}",
    str(proto_root / "granflux" / "v1" / "granflux.proto"),
])
assert code == 0, f"protoc exited {code}"
sys.path.insert(0, out)
from granflux.v1 import granflux_pb2 as pb  # noqa: E402
from granflux.v1 import granflux_pb2_grpc as rpc  # noqa: E402

target = url.removeprefix("http://")
token = os.environ.get("GRANFLUX_TOKEN")
auth = [("authorization", f"Bearer {token}")] if token else []
with grpc.insecure_channel(target) as channel:
    sweeps = rpc.SweepsStub(channel)
    listed = sweeps.ListSweeps(pb.ListSweepsRequest(), metadata=auth).sweeps
    # States are proto enums: the name users see is the value's name
    # without its prefix, in lower case (SWEEP_STATE_DONE -> done).
    def state_name(s):
        return pb.SweepState.Name(s.state).removeprefix("SWEEP_STATE_").lower()

    print("grpc sweeps:", ",".join(f"{s.sweep_id}:{s.name}:{state_name(s)}" for s in listed))
    first = listed[0].sweep_id
    status = sweeps.GetSweep(pb.GetSweepRequest(sweep_id=first), metadata=auth)
    print("grpc jobs done:", status.jobs_done)
    data = b"".join(p.data for p in sweeps.PullTable(pb.PullTableRequest(sweep_id=first, table="points"), metadata=auth))
    pulled = pq.read_table(pa.BufferReader(data))
    print("grpc pulled points:", pulled.num_rows)

    # Server reflection as the Python client speaks it (v1alpha).
    from grpc_reflection.v1alpha.proto_reflection_descriptor_database import ProtoReflectionDescriptorDatabase

    services = sorted(ProtoReflectionDescriptorDatabase(channel).get_services())
    print("reflection services:", ",".join(services))
