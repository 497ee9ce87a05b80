"""The extension's first use with a shipped kernel seed (real bpy, installed from a zip).

The zip is built as `make extension` builds the Linux one, but its seed holds only the text
parsers' kernels (``addon.kernels`` group ``read``, compiled in about 15 s for a generic CPU under
the extension's package name) so the test stays short; the full seed differs only in how many
kernels it holds. Enabling the extension must seed numba's cache in the user folder (never in the
extension's own), switch numba to the seed's CPU name, and the first import must load the
parser's kernels from that cache instead of compiling them. A seed with a corrupt file must just
be ignored for that kernel: the import still works and the kernel compiles.
"""

import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT
from tests.blender.extension_zip import build_linux_zip, run_installed_check

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def seeded_zip(tmp_path_factory):
    pytest.importorskip("bpy")
    from addon import kernels
    out = tmp_path_factory.mktemp("dist")
    zip_path = build_linux_zip(out)
    seed = out / "seed"
    manifest = kernels.build_seed(seed, "generic", kernels.EXTENSION_PACKAGE, groups=["read"])
    assert manifest["cpu_name"] == "generic" and manifest["cpu_features"] == ""
    return zip_path, seed


def _check(zip_path, tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    result = run_installed_check("extension_seed_check.py", zip_path, tmp_path,
                                 "EXTENSION_SEED_CHECK", env)
    assert result["enabled"] and result["import_result"] == ["FINISHED"], result
    assert result["n_vertices"] == 3, result
    assert result["cache_files_in_extension"] == [], result
    assert result["cache_in_user_dir"], result
    return result


def _add_seed(zip_path, seed, tmp_path):
    import shutil
    target = tmp_path / zip_path.name
    shutil.copyfile(zip_path, target)
    add = subprocess.run([sys.executable, str(ROOT / ".ci" / "add_kernel_seed.py"), str(target),
                          str(seed)], capture_output=True, text=True)
    assert add.returncode == 0, add.stderr
    return target


def test_first_use_loads_the_seeded_kernels(seeded_zip, tmp_path):
    zip_path, seed = seeded_zip
    result = _check(_add_seed(zip_path, seed, tmp_path), tmp_path)
    assert result["seed"]["used"] and result["seed"]["kernels"] == len(result["seeded_kernels"]) >= 2, result
    assert result["numba_cpu_name"] == "generic", result
    # every kernel the import runs was seeded and loaded: none compiled
    assert set(result["seeded_kernels"]) <= set(result["loaded_from_cache"]), result
    assert result["compiled"] == [], result
    assert len(result["seeded_files"]) == 2 * len(result["seeded_kernels"]), result


def test_a_corrupt_seed_file_is_ignored(seeded_zip, tmp_path):
    import shutil
    zip_path, seed = seeded_zip
    spoilt = shutil.copytree(seed, tmp_path / "seed")
    manifest = json.loads((spoilt / "manifest.json").read_text())
    data = sorted(rel for rel in manifest["files"] if "_parse_block" in rel and rel.endswith(".nbc"))[0]
    raw = bytearray((spoilt / data).read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    (spoilt / data).write_bytes(bytes(raw))
    result = _check(_add_seed(zip_path, spoilt, tmp_path), tmp_path)
    assert result["seed"]["used"] and result["seed"]["bad"] == 1, result
    parse = [k for k in result["seeded_kernels"] if "_parse_block" in k]
    assert parse and set(parse) <= set(result["compiled"]), result
    others = set(result["seeded_kernels"]) - set(parse)
    assert others and others <= set(result["loaded_from_cache"]), result
