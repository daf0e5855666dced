"""The packaged FMUs carry everything they need: copied out of the build tree, with the
repository's `target/` and `models/` hidden (a private mount namespace with empty tmpfs over them)
and an empty environment, each one still runs under fmpy; its binary links only the C runtime,
and no newer glibc than 2.28.

Why 2.28: an FMU is copied into other people's simulation tools, and those often run on
long-supported enterprise or LTS systems. glibc 2.28 is that of RHEL 8 (Rocky, Alma and Oracle
Linux 8) and Debian 10; Ubuntu 20.04 has 2.31. A binary linked on the build machine would need
that machine's glibc (GLIBC_2.34 symbols when linked on Debian 12), which fails to load there.
`cargo xtask fmu` therefore links the binary with cargo-zigbuild against glibc 2.28 (target
`x86_64-unknown-linux-gnu.2.28`, see xtask/src/main.rs); this test keeps it that way.

Hiding the tree proves the FMU reads its robot description from its own `resources/` and loads no
file of the build. The namespace is a plain mount namespace where the test may make one (root with
CAP_SYS_ADMIN, as in the CI container), else one inside a new user namespace (unprivileged user
namespaces); where neither can be made the test fails and says why.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, fmu_path

# The C runtime every Linux process has; nothing else may be needed.
ALLOWED_LIBRARIES = {
    "libc.so.6",
    "libm.so.6",
    "libgcc_s.so.1",
    "ld-linux-x86-64.so.2",
    "libpthread.so.0",
    "libdl.so.2",
    "librt.so.1",
}
# RHEL 8 / Debian 10 (Ubuntu 20.04 has 2.31): the glibc xtask links against (see the docstring).
MAX_GLIBC = (2, 28)

BINARY = {2: "binaries/linux64/PreImpact.so", 3: "binaries/x86_64-linux/PreImpact.so"}

CHILD = r"""
import json, sys
import numpy as np
from fmpy import simulate_fmu
result = simulate_fmu(sys.argv[1], stop_time=0.5, step_size=0.001, output_interval=0.001,
                      output=[f"tau[{i}]" for i in range(1, 8)])
tau = np.array([[row[f"tau[{i}]"] for i in range(1, 8)] for row in result])
print(json.dumps({"rows": len(result), "finite": bool(np.isfinite(tau).all()),
                  "max_abs": float(np.abs(tau).max()), "tau0": tau[0].tolist()}))
"""


def _binary(tmp_path: Path, version: int) -> Path:
    with zipfile.ZipFile(fmu_path(version)) as z:
        z.extract(BINARY[version], tmp_path)
    return tmp_path / BINARY[version]


@pytest.mark.parametrize("version", [2, 3])
def test_the_binary_links_only_the_c_runtime(tmp_path: Path, version: int) -> None:
    so = _binary(tmp_path, version)
    dynamic = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dynamic))
    assert needed, "readelf found no NEEDED entries: the parse is broken"
    assert needed <= ALLOWED_LIBRARIES, f"{so.name} needs {sorted(needed - ALLOWED_LIBRARIES)}"
    versions = subprocess.run(["readelf", "-V", str(so)], capture_output=True, text=True, check=True).stdout
    glibc = {tuple(int(x) for x in v.split(".")) for v in re.findall(r"GLIBC_(\d+\.\d+(?:\.\d+)?)", versions)}
    assert glibc, "no GLIBC symbol versions found: the parse is broken"
    assert max(glibc) <= MAX_GLIBC, (
        f"{so.name} needs GLIBC {max(glibc)}, more than {MAX_GLIBC}: package it with `cargo xtask fmu`,"
        " which links with cargo-zigbuild against glibc 2.28"
    )
    assert "RUNPATH" not in dynamic and "RPATH" not in dynamic, "the binary must not point into the build tree"


def _mount_namespace() -> list[str]:
    """The `unshare` command line that gives a private mount namespace here, or a test failure
    naming both ways tried and why each failed."""
    if shutil.which("unshare") is None:
        pytest.fail("unshare (util-linux) is needed to hide the build tree; install util-linux")
    tried = []
    for prefix in (["unshare", "--mount"], ["unshare", "--user", "--map-root-user", "--mount"]):
        probe = subprocess.run([*prefix, "sh", "-c", "mount -t tmpfs none /mnt"], capture_output=True, text=True)
        if probe.returncode == 0:
            return prefix
        tried.append(f"{' '.join(prefix)}: {probe.stderr.strip()}")
    pytest.fail("cannot create a mount namespace here to hide the build tree:\n" + "\n".join(tried))


@pytest.mark.parametrize("version", [2, 3])
def test_a_copied_fmu_runs_with_the_build_tree_hidden(tmp_path: Path, version: int) -> None:
    namespace = _mount_namespace()
    copy = tmp_path / "elsewhere" / fmu_path(version).name
    copy.parent.mkdir()
    shutil.copy(fmu_path(version), copy)
    hide = " && ".join(f"mount -t tmpfs none {d}" for d in (ROOT / "target", ROOT / "models"))
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    cmd = [
        *namespace,
        "sh",
        "-c",
        f'{hide} && exec env -i PATH=/usr/bin:/bin HOME="$0" "$1" -I "$2" "$3"',
        str(tmp_path),
        sys.executable,
        str(script),
        str(copy),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, f"fmpy failed on the copied FMU:\n{proc.stderr[-3000:]}"
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["rows"] >= 500
    assert out["finite"]
    assert 0 < out["max_abs"] <= 87.0
    # The hidden tree really was hidden: the namespace saw empty directories.
    check = subprocess.run(
        [*namespace, "sh", "-c", f"{hide} && ls -A {ROOT / 'models'} | wc -l"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert check.stdout.strip() == "0"
