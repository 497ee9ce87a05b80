"""numba's compiled kernels, built ahead of time, and a user's kernel cache seeded from them.

A fresh install compiles every ``@njit(cache=True)`` kernel the scan -> mesh -> simplify -> film
chain uses the first time it runs (about two minutes of CPU on a 2-core laptop, most of it the
simplifier and the fusion's denoising). Two ways round that are below; both run a *warm-up
module* (one with ``warm_chain(group, work_dir, progress)``, which runs every kernel of a group
once on small generated data, so each compiles for exactly the argument types a real run
passes) in child processes, under a chosen package name and CPU (:func:`compile_chain`). The
add-on's warm-up module is :mod:`addon.kernels`: it reads and writes scan files, so it sits
above core and formats, and passes its own name here, where only the children import it. This
module is the half that knows numba's cache and nothing of the chain: it makes the cache the
children wrote a seed (:func:`build_seed`, :func:`collect_seed`), checks a seed
(:func:`check_seed`), copies one into a user's cache (:func:`seed_cache`,
:func:`use_shipped_seed`) and compiles for this machine's CPU in the background
(:func:`start_background_compile`); it imports nothing of the add-on outside core.

* **A checkout** (``make film``, ``make test``): ``python -m addon.kernels warm`` fills the
  checkout's own cache (numba's default ``__pycache__`` folders, code for this machine's CPU)
  in two processes at once, before the first real run.
* **The extension zip**: ``python -m addon.kernels build OUT`` compiles the chain under the
  module names Blender gives an installed extension (``bl_ext.user_default.scanreel``) into a
  scratch cache and copies the files to ``OUT/<source folder>/``, with a manifest (numba,
  llvmlite and Python versions, target, CPU name, the SHA-256 of every source file and of every
  cache file). ``make extension`` ships that folder in the Linux zip as ``kernel_seed/``. At
  first use :func:`seed_cache` copies the files into ``NUMBA_CACHE_DIR`` under the folder numba
  computes for where the sources really are (:func:`numba_subpath`), never into the extension's
  own folder.

numba keys a cache entry on the signature, the LLVM target triple, the CPU name and features
and the SHA-256 of the source file's content, and rebuilds a loaded entry's globals by
importing the module by name. So a seed is used only when all of these match; :func:`check_seed`
refuses any other (another numba, another package name, a changed source file, a file whose
checksum is wrong) and the kernels then simply compile as without a seed. A code for a
portable seed must not assume the builder's CPU: the shipped seed is built with
``NUMBA_CPU_NAME=generic`` (features empty, numba's own default for ``generic``), and only a
process that runs with that CPU name finds it.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .background import BackgroundJob

#: the folder of the extension (and of a checkout) that holds the package ``addon``
ROOT = Path(__file__).resolve().parents[2]
#: the seed's folder inside an installed extension (``make extension`` adds it to the Linux zip)
SEED_FOLDER = "kernel_seed"
MANIFEST = "manifest.json"
#: bump when the seed's layout or manifest changes meaning
SEED_FORMAT = 1
#: the package name Blender gives the extension installed from a zip (Install from Disk)
EXTENSION_PACKAGE = "bl_ext.user_default.scanreel"

def root_package() -> str:
    """The package this code runs under: ``""`` in a checkout (the top package is ``addon``),
    ``bl_ext.<repo>.scanreel`` in an installed extension."""
    name = __spec__.name if __spec__ is not None else __name__   # also under ``python -m``
    suffix = ".addon.core.kernel_cache"
    return name[:-len(suffix)] if name.endswith(suffix) else ""


def numba_subpath(source_dir) -> str:
    """The folder (relative to ``NUMBA_CACHE_DIR``) numba keeps the cache of the Python files in
    ``source_dir`` in: numba's own function, fed a file path in that folder."""
    from numba.core.caching import _CacheLocator
    return _CacheLocator.get_suitable_cache_subpath(os.path.join(os.path.abspath(source_dir),
                                                                 "x.py"))


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _source_files(root) -> dict:
    """``{relative posix path: sha256}`` of every Python file of the package under ``root``."""
    root = Path(root)
    return {p.relative_to(root).as_posix(): _sha256(p)
            for p in sorted((root / "addon").rglob("*.py")) if "__pycache__" not in p.parts}


def checkout_digest(root=ROOT) -> str:
    """The SHA-256 of the sources under ``root`` and of this process's numba target
    (:func:`_target`): what a checkout's compiled cache is good for (the ``warm --stamp``)."""
    return hashlib.sha256(json.dumps([_source_files(root), _target()],
                                     sort_keys=True).encode()).hexdigest()


def _target() -> dict:
    """What numba's cache key holds besides the signature, for this process."""
    import llvmlite
    import numba
    from numba.core import config
    import llvmlite.binding as ll
    from numba.core.codegen import get_host_cpu_features
    return {"numba": numba.__version__, "llvmlite": llvmlite.__version__,
            "python": sys.implementation.cache_tag, "abiflags": getattr(sys, "abiflags", ""),
            "triple": ll.get_process_triple(), "machine": platform.machine().lower(),
            "system": sys.platform,
            "cpu_name": config.CPU_NAME or ll.get_host_cpu_name(),
            "cpu_features": (config.CPU_FEATURES if config.CPU_FEATURES is not None
                             else get_host_cpu_features())}


# ---------------------------------------------------------------- compiling the chain

_CHILD = """\
import importlib, importlib.util, os, sys, tempfile, types
root, package, module, work = sys.argv[1:5]
groups = sys.argv[5:]
if os.environ.get("SCANREEL_KERNEL_NICE") and hasattr(os, "nice"):
    os.nice(int(os.environ["SCANREEL_KERNEL_NICE"]))
if package:
    # an installed extension's names (bl_ext.<repo>.scanreel) without Blender: empty parents,
    # then the extension's own root package from its folder
    parts = package.split(".")
    for i in range(1, len(parts)):
        name = ".".join(parts[:i])
        sys.modules.setdefault(name, types.ModuleType(name)).__path__ = []
    spec = importlib.util.spec_from_file_location(package, root + "/__init__.py",
                                                  submodule_search_locations=[root])
    top = importlib.util.module_from_spec(spec)
    sys.modules[package] = top
    spec.loader.exec_module(top)
    prefix = package + "."
else:
    sys.path.insert(0, root)
    prefix = ""
warm = importlib.import_module(prefix + module)
with tempfile.TemporaryDirectory(prefix="scanreel-warm-") as scratch:
    for group in groups:
        warm.warm_chain(group, work or scratch, progress=lambda m: print(m, flush=True))
if os.environ.get("SCANREEL_KERNEL_MARKER"):
    with open(os.environ["SCANREEL_KERNEL_MARKER"], "w") as f:
        f.write(" ".join(groups) + "\\n")
"""


def compile_chain(module, rounds, package="", env=None, root=ROOT, quiet=False) -> float:
    """Run the warm-up module ``module`` (its dotted name under the package root, for example
    ``"addon.kernels"``; it has ``warm_chain(group, work_dir, progress)``) in child processes
    under ``package``'s module names (``""``: as a checkout).

    ``rounds`` is a list of rounds, each a list of processes run side by side, each a tuple of
    the groups that process warms in order (``[[("scan",), ("simplify",)], [("film",)]]``);
    the processes of all rounds share one scratch folder for the files they generate. ``env``
    is the children's environment (default: this process's; ``NUMBA_CACHE_DIR`` and
    ``NUMBA_CPU_NAME`` there decide where and for which CPU they compile). Returns the wall
    seconds. Raises RuntimeError with the child's output when one fails.
    """
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="scanreel-warm-") as work:
        for procs in rounds:
            started = [(groups, subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(root), package, module, work, *groups],
                env=dict(os.environ if env is None else env), stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
                for groups in procs]
            failed = []
            for groups, p in started:
                out, _ = p.communicate()
                if not quiet:
                    for line in out.splitlines():
                        print(f"  [{','.join(groups)}] {line}", flush=True)
                if p.returncode != 0:
                    failed.append(f"{','.join(groups)} exited {p.returncode}:\n{out[-3000:]}")
            if failed:
                raise RuntimeError("kernel warm-up failed: " + "\n".join(failed))
    return time.perf_counter() - t0


# ---------------------------------------------------------------- building a seed

def build_seed(out_dir, module, rounds, cpu_name="generic", package=EXTENSION_PACKAGE,
               root=ROOT) -> dict:
    """Compile the warm-up module ``module``'s ``rounds`` (:func:`compile_chain`) under
    ``package``'s module names into a scratch cache and make it a seed in ``out_dir``
    (:func:`collect_seed`). ``cpu_name`` None compiles for this machine's CPU (not portable).
    Returns the manifest.
    """
    with tempfile.TemporaryDirectory(prefix="scanreel-seed-") as tmp:
        env = {k: v for k, v in os.environ.items()
               if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
        env["NUMBA_CACHE_DIR"] = str(Path(tmp) / "cache")
        if cpu_name:
            env["NUMBA_CPU_NAME"] = cpu_name
        seconds = compile_chain(module, rounds, package, env, root)
        target = json.loads(subprocess.run(
            [sys.executable, "-c", "import json, sys; sys.path.insert(0, sys.argv[1]); "
             "from addon.core.kernel_cache import _target; print(json.dumps(_target()))",
             str(root)], env=env, capture_output=True, text=True, check=True).stdout)
        return collect_seed(env["NUMBA_CACHE_DIR"], out_dir, root, package, target,
                            compile_seconds=round(seconds, 1))


def collect_seed(cache_dir, out_dir, root, package, target, **extra) -> dict:
    """Copy the cache files numba wrote into ``cache_dir`` (its ``NUMBA_CACHE_DIR``) for the
    sources under ``root`` to ``out_dir`` (replaced): ``<source folder relative to
    root>/<numba's file name>``, plus :data:`MANIFEST` with ``target`` (:func:`_target` of the
    compiling process), ``package``, the SHA-256 of every source and cache file and ``extra``.
    Returns the manifest.
    """
    cache, out, root = Path(cache_dir), Path(out_dir), Path(root)
    sources = _source_files(root)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    files = {}
    for folder in sorted({Path(rel).parent.as_posix() for rel in sources}):
        src = cache / numba_subpath(root / folder)
        if not src.is_dir():
            continue
        for f in sorted(src.iterdir()):
            if f.suffix in (".nbi", ".nbc"):
                (out / folder).mkdir(parents=True, exist_ok=True)
                shutil.copyfile(f, out / folder / f.name)
                files[f"{folder}/{f.name}"] = _sha256(f)
    if not files:
        raise RuntimeError(f"kernel seed: no cache files in {cache} for the sources in {root}")
    manifest = {"format": SEED_FORMAT, "package": package, **target, "sources": sources,
                "files": files, **extra}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True), encoding="utf-8")
    return manifest


# ---------------------------------------------------------------- using a seed

def check_seed(seed_dir, root=ROOT, package=None) -> tuple[dict | None, str]:
    """``(manifest, "")`` when the seed in ``seed_dir`` fits this process and the sources under
    ``root``, else ``(None, why)``: no or unreadable manifest, another seed format, numba,
    llvmlite, Python, target triple, CPU name (``NUMBA_CPU_NAME``), package name, or a source
    file that differs from the one the seed was compiled from."""
    try:
        manifest = json.loads((Path(seed_dir) / MANIFEST).read_text(encoding="utf-8"))
        if not isinstance(manifest, dict) or manifest.get("format") != SEED_FORMAT:
            return None, "another seed format"
        mine = _target()
        for key in ("numba", "llvmlite", "python", "abiflags", "triple", "cpu_name", "cpu_features"):
            if manifest.get(key) != mine[key]:
                return None, f"{key} {manifest.get(key)!r}, this process {mine[key]!r}"
        wanted = root_package() if package is None else package
        if manifest.get("package") != wanted:
            return None, f"built for package {manifest.get('package')!r}, running as {wanted!r}"
        if manifest.get("sources") != _source_files(root):
            return None, "the sources differ from the ones the seed was compiled from"
        if not isinstance(manifest.get("files"), dict) or not manifest["files"]:
            return None, "no files listed"
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
        return None, f"unreadable manifest ({exc.__class__.__name__}: {exc})"
    return manifest, ""


def _index_is_fresh(index_path, source_path) -> bool:
    """Whether numba's index file at ``index_path`` is readable and made from the current
    ``source_path`` (its stamp is the SHA-256 of the source, as numba's own check)."""
    import pickle

    import numba
    try:
        with open(index_path, "rb") as f:
            version = pickle.load(f)
            data = f.read()
        if version != numba.__version__:
            return False
        stamp, _ = pickle.loads(data)
        return stamp == hashlib.sha256(Path(source_path).read_bytes()).digest()
    except Exception:   # noqa: BLE001 - any unreadable index is as good as none
        return False


def seed_cache(seed_dir, cache_dir, root=ROOT, package=None) -> dict:
    """Copy a seed's cache files into ``cache_dir`` (``NUMBA_CACHE_DIR``), under the folder
    numba computes for each source folder under ``root``.

    Only a seed :func:`check_seed` accepts is used. A kernel whose files do not match their
    checksums is left out, so it compiles normally; a kernel whose index in ``cache_dir`` is
    already fresh (compiled or seeded before) is left as it is. Each file is written under a
    temporary name and renamed, data files before the index that points at them. Nothing is
    written under ``root``.

    Returns ``{"used": bool, "why": str, "kernels": seeded, "skipped": already there,
    "bad": failed checksums}``.
    """
    manifest, why = check_seed(seed_dir, root, package)
    report = {"used": False, "why": why, "kernels": 0, "skipped": 0, "bad": 0}
    if manifest is None:
        return report
    seed_dir, cache_dir, root = Path(seed_dir), Path(cache_dir), Path(root)
    kernels = {}       # (folder, file name base) -> [relative paths], index last
    for rel in manifest["files"]:
        folder, _, name = rel.rpartition("/")
        base = name.rsplit(".", 2)[0] if name.endswith(".nbc") else name[:-len(".nbi")]
        kernels.setdefault((folder, base), []).append(rel)
    for (folder, base), rels in sorted(kernels.items()):
        rels.sort(key=lambda r: r.endswith(".nbi"))
        if not any(r.endswith(".nbi") for r in rels):
            report["bad"] += 1
            continue
        if any(not (seed_dir / r).is_file() or _sha256(seed_dir / r) != manifest["files"][r]
               for r in rels):
            report["bad"] += 1
            continue
        dest = cache_dir / numba_subpath(root / folder)
        index = dest / Path(next(r for r in rels if r.endswith(".nbi"))).name
        source = root / folder / (base.split(".", 1)[0] + ".py")
        if index.exists() and _index_is_fresh(index, source):
            report["skipped"] += 1
            continue
        dest.mkdir(parents=True, exist_ok=True)
        for r in rels:
            target = dest / Path(r).name
            tmp = target.with_name(target.name + f".seed-{os.getpid()}")
            shutil.copyfile(seed_dir / r, tmp)
            os.replace(tmp, target)
        report["kernels"] += 1
    report["used"] = True
    return report


#: the report of the last :func:`use_shipped_seed` in this process (None: not called)
LAST_SEED = None
#: the child of :func:`start_background_compile` (its ``process``); stopped when this process exits
BACKGROUND = BackgroundJob()


def host_marker(cache_dir, root=ROOT) -> Path:
    """The file a finished :func:`start_background_compile` leaves in ``cache_dir``: it names
    the sources' digest and this machine's CPU, so an update or another CPU compiles again."""
    import llvmlite.binding as ll
    digest = hashlib.sha256(json.dumps(_source_files(root), sort_keys=True).encode()).hexdigest()
    return Path(cache_dir) / f"kernel-host-{digest[:16]}-{ll.get_host_cpu_name()}.done"


def start_background_compile(cache_dir, module, groups, root=ROOT, package=None, nice=10):
    """Compile the kernels of the warm-up module ``module``'s ``groups`` (as in
    :func:`compile_chain`, one process) for this machine's CPU into ``cache_dir`` in a child
    process at low priority (``nice``, POSIX), unless a finished one left its
    :func:`host_marker`; returns the ``subprocess.Popen`` (None: nothing to do, or no Python
    to run it with).

    For a first use without a usable seed (macOS and Windows zips carry none) and, after a
    first use on the portable seed, to replace it with code for this CPU at the next start.
    The child runs this package under its own name (``package``, default this process's) with
    this process's module path, ``NUMBA_CPU_NAME`` removed; its output is discarded. It is
    stopped when this process exits (:data:`BACKGROUND`): numba writes each kernel's files
    whole, so what it compiled so far stays cached and the next start carries on from there.
    """
    job = BACKGROUND.running()
    if job is not None:
        return job
    marker = host_marker(cache_dir, root)
    if marker.is_file() or Path(sys.executable).stem.lower().startswith("blender"):
        return None         # done; or an old Blender whose sys.executable is not a Python
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")}
    env.update(NUMBA_CACHE_DIR=str(cache_dir), SCANREEL_KERNEL_MARKER=str(marker),
               SCANREEL_KERNEL_NICE=str(int(nice)),
               PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    package = root_package() if package is None else package
    return BACKGROUND.start([sys.executable, "-c", _CHILD, str(root), package, module, "", *groups],
                            env)


def _numba_started() -> bool:
    """Whether numba in this process has created its CPU code generator (then its CPU name can
    no longer change: code and cache keys would disagree)."""
    if "numba" not in sys.modules:
        return False
    from numba.core.registry import cpu_target
    return "_toplevel_target_context" in vars(cpu_target)


def _set_cpu_name(name) -> None:
    if name is None:
        os.environ.pop("NUMBA_CPU_NAME", None)
    else:
        os.environ["NUMBA_CPU_NAME"] = name
    if "numba" in sys.modules:          # imported already: make it read the setting again
        sys.modules["numba"].config.reload_config()


#: after a first use on the portable (generic) seed, compile the kernels for this machine's
#: CPU in the background, and run on those from the next start: decided by measurement (see
#: tests/bench/bench_coldstart.py's notes: generic code is slower on the mesh and simplify steps)
RECOMPILE_FOR_HOST = True


def use_shipped_seed(cache_dir, root=ROOT, package=None, background=None) -> dict:
    """At first use of an installed extension: seed ``cache_dir`` (the ``NUMBA_CACHE_DIR`` in
    use) from ``root/kernel_seed`` and make this process use the seed's CPU name; with
    ``background`` (a callable that starts a compile for this machine's CPU and returns its
    process or None: :func:`start_background_compile` of the warm-up module, as
    :func:`addon.kernels.use_shipped_seed` passes it), compile for this CPU meanwhile.

    The seed is compiled for a portable CPU (``generic``), and numba finds an entry only under
    the CPU name it runs with, so a usable seed sets ``NUMBA_CPU_NAME`` for this process (and
    the processes it starts). The seed is not used when there is none (the macOS and Windows
    zips), when ``NUMBA_CPU_NAME`` is set to another name, when numba already compiles in this
    process for another CPU, when :func:`seed_cache` refuses it, or when the background
    compile for this CPU has finished at an earlier start (:func:`host_marker`, with
    :data:`RECOMPILE_FOR_HOST`): the kernels then load or compile for this CPU as without a
    seed, and the background compile starts when not finished yet. The copying runs once per
    seed: a marker file in ``cache_dir`` names the manifest's digest. Never raises for a bad
    seed; the reason is in the report (kept in :data:`LAST_SEED`), and ``report["background"]``
    says whether a background compile was started.
    """
    global LAST_SEED
    seed, cache_dir = Path(root) / SEED_FOLDER, Path(cache_dir)
    report = {"used": False, "why": "", "kernels": 0, "skipped": 0, "bad": 0, "background": False}
    LAST_SEED = report

    def compile_for_host():
        try:
            report["background"] = background() is not None
        except Exception as exc:   # noqa: BLE001 - only a missed speed-up; never stop loading
            report["why"] += f"; no background compile ({exc.__class__.__name__}: {exc})"
        return report

    try:
        raw = (seed / MANIFEST).read_bytes()
        cpu = json.loads(raw)["cpu_name"]
    except FileNotFoundError:
        report["why"] = "no kernel seed shipped for this platform"
        return compile_for_host() if background else report
    except (OSError, ValueError, TypeError, KeyError) as exc:
        report["why"] = f"unreadable manifest ({exc.__class__.__name__})"
        return compile_for_host() if background else report
    before = os.environ.get("NUMBA_CPU_NAME") or None
    if before not in (None, cpu):
        report["why"] = f"NUMBA_CPU_NAME is {before!r}, the seed is for {cpu!r}"
        return report
    if before is None and _numba_started():
        from numba.core import config
        if config.CPU_NAME != cpu:
            report["why"] = "numba already compiles for this CPU in this process"
            return compile_for_host() if background else report
    if before is None and RECOMPILE_FOR_HOST and host_marker(cache_dir, root).is_file():
        report["why"] = "the kernels were compiled for this CPU at an earlier start"
        return report
    marker = cache_dir / f"kernel-seed-{hashlib.sha256(raw).hexdigest()[:16]}.json"
    _set_cpu_name(cpu)
    if marker.is_file():
        report.update(used=True, why="seeded at an earlier start")
    else:
        try:
            report.update(seed_cache(seed, cache_dir, root, package))
        except Exception as exc:     # noqa: BLE001 - a seed must never stop the add-on loading
            report.update(used=False, why=f"seeding failed ({exc.__class__.__name__}: {exc})")
        if not report["used"]:
            _set_cpu_name(before)
            return compile_for_host() if background else report
        try:
            marker.write_text(json.dumps(report), encoding="utf-8")
        except OSError:
            pass                     # seeded again next time: a second or two, nothing breaks
    if background and RECOMPILE_FOR_HOST and before is None:
        compile_for_host()
    return report
