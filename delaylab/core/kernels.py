"""The compiler of the pure kernels: numba's ``njit`` where numba imports, else the function as written.

Every algorithm of the nodes (each predictor, the controller, the receiver, the robot's command handling, the
trajectory, the cloud's model) is written once, as a kernel: a function over plain numpy arrays and numbers,
in the subset of Python that numba compiles.  The node classes hold the state and call the kernels; the
compiled lockstep rollout calls the very same kernels from its compiled loop.  The engines therefore agree
by construction, bit for bit.

Compiled kernels are cached on disk (``cache=True``), in a folder per version of the kernels' source
(:func:`source_stamp`, by content: a machine compiles each version once, whatever folder it is checked out
in).  A compile that happens says so on stderr (:func:`announce_compiles`).  ``nogil``: a real-time
process's zenoh threads run while its node computes.  ``error_model="numpy"``: a division by zero gives inf or
nan as numpy does, compiled or not (Python's ZeroDivisionError would make the two modes differ).  With
``NUMBA_DISABLE_JIT=1``, or without numba, the kernels run as plain Python: slower, the same results.

State handed to kernels is a ``NamedTuple`` of arrays (fields by name inside a kernel).  Called from Python,
a kernel takes its state as a plain tuple and rebuilds the named one (``State(*raw)``): numba types a plain
tuple of arrays in a few hundred nanoseconds, a named one in several microseconds.

``call_c`` calls a C function of MuJoCo's, one taking ``(const mjModel*, mjData*)``, through its address: the
compiled rollout steps the plant with it, and the cloud's MuJoCo model (cloud_node.model) runs its dynamics.
It exists compiled only: without numba, or with ``NUMBA_DISABLE_JIT``, calling it raises.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
import time
from pathlib import Path

try:
    import numba
except ImportError as exc:  # a dependency; without it everything still runs, interpreted
    numba = None
    MISSING = f"numba does not import ({exc})"
else:
    MISSING = None

_ROOT = Path(__file__).resolve().parents[2]
_PACKAGES = ("delaylab", "cloud_node", "robot_node")
# A line that makes a kernel (``@kernel``, ``@kernels.kernel(...)``, ``@dispatch``).
_DEFINES = re.compile(rb"^\s*@(?:kernels\.)?(?:kernel|dispatch)\b", re.MULTILINE)


def kernel_modules() -> list[Path]:
    """The source files that define kernels, and this compiler itself, in path order."""
    here = Path(__file__).resolve()
    return [path for package in _PACKAGES for path in sorted((_ROOT / package).rglob("*.py"))
            if path.resolve() == here or _DEFINES.search(path.read_bytes())]


def source_stamp() -> str:
    """A hash of the kernels' source (every module that defines one: its path in the package and its text) and
    of the versions of numba and llvmlite; no absolute path, no modification time.

    numba's cache checks only the source of the function it caches, but a compiled kernel holds the code of the
    kernels it calls, from other files: after an edit to one of those it would load stale code.  The cache
    therefore lives in a folder of this stamp, so any kernel edit compiles everything again, and two checkouts
    of the same source share one cache.
    """
    digest = hashlib.sha256()
    if numba is not None:
        import llvmlite

        digest.update(f"numba {numba.__version__} llvmlite {llvmlite.__version__}\0".encode())
    for path in kernel_modules():
        digest.update(path.relative_to(_ROOT).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> str:
    """NUMBA_CACHE_DIR (or ~/.cache/delaylab/numba, XDG's cache folder) / the source stamp."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "delaylab", "numba")
    return os.path.join(base, source_stamp())


if numba is not None:
    from numba.core import caching

    class _SourceLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """numba's cache location for delaylab's kernels: cache_dir() / the file's folder inside the package.

        numba's own locators name the folder by a hash of the source file's absolute path, so a second clone,
        a non-editable install or a CI checkout would compile everything again; numba itself stamps each
        entry by the file's content (numba.core.caching._hash_source_file).
        """

        _dir = None

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            if _SourceLocator._dir is None:
                _SourceLocator._dir = cache_dir()
            inside = Path(py_file).resolve().relative_to(_ROOT)
            self._cache_path = os.path.join(_SourceLocator._dir, *inside.parent.parts)

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = Path(py_file).resolve().relative_to(_ROOT)
            except (ValueError, OSError):
                return None  # not delaylab's: numba's own locators
            if not inside.parts or inside.parts[0] not in _PACKAGES:
                return None
            return super().from_function(py_func, py_file)

    caching.CacheImpl._locator_classes.insert(0, _SourceLocator)


def compiled() -> bool:
    """True when kernels are compiled (numba imports and NUMBA_DISABLE_JIT is not set)."""
    return numba is not None and not numba.config.DISABLE_JIT


def kernel(fn=None, *, inline: bool = False, internal: bool = False):
    """``fn`` compiled by numba (cached, GIL released, numpy's floating-point errors), or as written.

    ``inline``: compiled into each caller at numba's IR level (``inline="always"``), for a small helper with
    few callers.  Each inlined call site is typed and lowered again, so inlining a kernel that is called from
    many places multiplies the compile; a call that is not inlined is a call that LLVM may still inline.

    ``internal``: called only from other kernels, never from Python, so numba makes no CPython wrapper for it
    (the code that unboxes each array of its arguments): for a kernel that takes a predictor unit's state, the
    wrapper is about half of its compile.
    """
    if fn is None:
        return lambda f: kernel(f, inline=inline, internal=internal)
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always" if inline else "never",
                      no_cpython_wrapper=internal)(fn)


def dispatch(stub):
    """A kernel ``name(state, ...)`` that calls the kernel ``stub`` names for the class of its first argument.

    ``stub`` is written ``def name(state, ...)``, with the parameters of the call; it is called with the class
    of ``state`` in its place (the other arguments, or their numba types, as they come) and returns the kernel
    to call with the same arguments.  Compiled, the choice is
    made once, when a caller is compiled (a numba ``overload``); as written, on every call.  This is how a loop
    over a cloud's predictor units calls each unit's own kernels, and no other unit's code is compiled into it.
    """
    import inspect

    params = list(inspect.signature(stub).parameters)

    def call(*args):
        return stub(type(args[0]), *args[1:])(*args)

    call.__name__ = call.__qualname__ = stub.__name__
    call.__doc__ = stub.__doc__
    if numba is not None:
        # numba wants a typer and an implementation whose parameters are named as the stub's: made from a fixed
        # template over those names.
        names = ", ".join(params)
        src = (f"def typer({names}):\n"
               f"    cls = getattr({params[0]}, 'instance_class', None)\n"
               f"    if cls is None:\n        return None\n"
               f"    target = stub(cls, {', '.join(params[1:])})\n"
               f"    def impl({names}):\n        return target({names})\n"
               f"    return impl\n")
        scope = {"stub": stub}
        exec(src, scope)  # noqa: S102
        # Not inline="always": numba 0.68 then compiled one unit's kernel where another's was called (paper.yaml's
        # shadow ran wrong and the loop diverged at 1.6 s); compiled apart, the impl costs about 1 s a unit.
        numba.extending.overload(call, jit_options={"nogil": True, "error_model": "numpy",
                                                    "no_cpython_wrapper": True})(scope["typer"])
    return call


def unrolled(items):
    """``for x in unrolled(items)``: a loop over a tuple whose items differ in type (numba's literal_unroll)."""
    return items


if numba is not None:
    unrolled = numba.literal_unroll  # noqa: F811


class Entry:
    """A kernel called from Python, always with arguments of the same types: after the first call, the
    compiled code's own entry point is called directly.  (numba's dispatch types every argument on every
    call: several microseconds for a state of tens of arrays.)"""

    __slots__ = ("fn", "_direct")

    def __init__(self, fn):
        self.fn = fn
        self._direct = None

    def __call__(self, *args):
        direct = self._direct
        if direct is not None:
            return direct(*args)
        out = self.fn(*args)
        if compiled():
            sig = tuple(numba.typeof(a) for a in args)
            found = self.fn.overloads.get(sig)
            if found is not None:
                self._direct = found.entry_point
        return out


if numba is not None:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def call_c(typingctx, fn, model, data):
        """``fn(model, data)``: a C function of signature ``void (const mjModel*, mjData*)`` (mj_step, mj_forward,
        mj_inverse, ...) through its address, with the addresses of an mjModel and an mjData.  No Python call,
        and cacheable: the addresses are arguments, none is baked into the compiled code."""
        sig = types.void(types.intp, types.intp, types.intp)

        def codegen(context, builder, signature, args):
            ptr = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
            return context.get_dummy_value()

        return sig, codegen
else:
    def call_c(fn, model, data):
        raise RuntimeError(f"call_c needs numba: {MISSING}")


FIRST_COMPILE = "1-3 min for a scenario's kernels on a 2-core machine"


def compile_seconds() -> float:
    """Seconds this process has spent compiling delaylab's kernels so far (loading from the cache is not
    compiling): a run reports its simulation time without them."""
    return _compiles.seconds


def announce_compiles(stream=None) -> None:
    """From now on, say on ``stream`` (stderr) when this process compiles a kernel, rather than loading it
    from the cache: once, what is compiled and where it is cached; then each kernel compiled, with its time.

    Nothing is said when every kernel comes from the cache.  Without numba, nothing is ever compiled.
    """
    _compiles.announce = True
    _compiles.stream = stream


class _Compiles:
    """What numba's compile events tell of delaylab's kernels: their time, and (once announced) a line each."""

    def __init__(self):
        self.seconds = 0.0
        self.announce = False
        self.stream = None
        self._depth = 0
        self._started: list[float] = []
        self._said = False

    def _say(self, text: str, end: str = "\n") -> None:
        if not self.announce:
            return
        try:  # the stream of the moment (a test harness swaps stderr), and never an error in a compile
            print(text, end=end, file=self.stream or sys.stderr, flush=True)
        except (OSError, ValueError):
            pass

    @staticmethod
    def _ours(ev) -> str | None:
        fn = getattr(ev.data.get("dispatcher"), "py_func", None)
        module = getattr(fn, "__module__", "") or ""
        return fn.__qualname__ if module.split(".")[0] in _PACKAGES else None

    def on_start(self, ev) -> None:
        self._depth += 1
        if self._depth != 1:
            return
        name = self._ours(ev)
        self._started.append(time.perf_counter() if name else -1.0)
        if name is None:
            return
        if self.announce and not self._said:
            self._said = True
            self._say(f"delaylab: compiling the simulation kernels this run uses with numba, once per machine "
                      f"and version ({FIRST_COMPILE}); cached in {cache_dir()}")
        self._say(f"delaylab:   compiling {name} ...", end="")

    def on_end(self, ev) -> None:
        self._depth -= 1
        if self._depth != 0 or not self._started:
            return
        t0 = self._started.pop()
        if t0 >= 0:
            took = time.perf_counter() - t0
            self.seconds += took
            self._say(f" {took:.1f} s")


_compiles = _Compiles()

if numba is not None:
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev):
            _compiles.on_start(ev)

        def on_end(self, ev):
            _compiles.on_end(ev)

    event.register("numba:compile", _Listener())
