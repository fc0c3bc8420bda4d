"""How models are written once and compiled: `stage` functions, a `kernel` per compiled entry point, and `borrow`.

A model is a set of small `stage` functions named after the maths, on floats, tuples and flat arrays. Called from
Python they are plain Python (no compiling, no dispatcher); called from a kernel they are compiled into it. A
`kernel` is the one numba-compiled entry point that composes them (the plant's frame: sitl/step.py; the autopilot's
estimator prediction and control cascade: autopilot/estimator/complementary.py, autopilot/control/cascade.py). With
NUMBA_DISABLE_JIT=1 the kernel is plain Python too: the same source, run as the readable reference.

numba's on-disk cache of a kernel is keyed on the kernel's own file only; a kernel that calls stage functions in other
files would silently keep old code after one of them changed. `kernel` keys it on the files of the stage functions it
reaches by name (`dependencies`) and of the modules it names for their constants as well. Only those: the plant's and
the autopilot's kernels each follow their own files, whichever of them a process happened to import first.

numba counts references to every array it passes: each call of a compiled helper, each view taken, adds an atomic
increment and decrement on the array's owner (NRT_incref / NRT_decref). In the plant's RK4 loop, with its many views
per derivative, those were three quarters of the step's time (measured with perf). A kernel borrows its arguments
once: the views it passes on carry no owner, so the counting costs a null test. The caller holds the real arrays for
the whole call, which is what makes the borrowing safe; a borrowed array must never be returned or stored.
"""

from __future__ import annotations

import inspect
import os
from types import ModuleType

import numba
from numba.core import caching, cgutils, config
from numba.extending import intrinsic, register_jitable
from numba.np.arrayobj import make_array

# error_model="numpy": a division by zero gives inf or nan instead of raising, so that no division carries a test and
# a branch to raise. Every division in a model has a non-zero divisor by construction (the airframe loader rejects
# non-physical values) or by an explicit guard.
JIT_OPTIONS = {"error_model": "numpy"}

_STAGES: dict[int, object] = {}  # every stage function, by id: what a kernel can reach and so depends on


def stage(fn):
    """A model's stage function: plain Python when called from Python, compiled into the kernel that calls it.

    numba compiles each stage function once, on its own, and then again inside the machine code of each function
    that calls it: keep the levels of composition few (cold compile time); the leaves may be many. Every stage is
    inlined into its caller by LLVM (numba's forceinline): the hot path has no calls with their arguments copied, and
    each stage compiles for one set of flags only (a callee inherits forceinline from its caller)."""
    _STAGES[id(fn)] = fn
    return register_jitable(forceinline=True, **JIT_OPTIONS)(fn)


def _names(code) -> set[str]:
    """The global and attribute names a code object uses, with those of the code nested in it."""
    names = set(code.co_names)
    for const in code.co_consts:
        if inspect.iscode(const):
            names |= _names(const)
    return names


def dependencies(fn) -> set[str]:
    """The source files of fn and of every stage function it reaches by name (a global of its module, or an
    attribute of a module it names: `battery.open_circuit_voltage`), and of those they reach in turn."""
    files: set[str] = set()
    todo, seen = [fn], set()
    while todo:
        f = todo.pop()
        if id(f) in seen:
            continue
        seen.add(id(f))
        files.add(os.path.abspath(inspect.getfile(f)))
        names = _names(f.__code__)
        spaces = [f.__globals__]
        modules_seen = set()
        while spaces:
            space = spaces.pop()
            for name in names:
                value = space.get(name) if isinstance(space, dict) else getattr(space, name, None)
                if isinstance(value, ModuleType) and id(value) not in modules_seen:
                    modules_seen.add(id(value))
                    spaces.append(value)  # a module named: its stages named by attribute (`atmosphere.pressure_Pa`)
                elif id(value) in _STAGES and _STAGES[id(value)] is value:
                    todo.append(value)
    return files


def source_stamp(files) -> tuple:
    """What a cached kernel is valid for: each file's modification time and size, as numba stamps its own file."""
    stamps = []
    for path in sorted(files):
        st = os.stat(path)
        stamps.append((path, st.st_mtime, st.st_size))
    return tuple(stamps)


def kernel(*modules: ModuleType):
    """Decorator: the process's compiled entry point, cached on disk for as long as its own file, the files of the
    stage functions it reaches (`dependencies`) and the files of `modules` (others whose constants it reads) are
    unchanged. Apply it after the stage functions it calls are defined and imported (a kernel ends its file)."""

    def wrap(fn):
        dispatcher = numba.njit(cache=True, **JIT_OPTIONS)(fn)
        if config.DISABLE_JIT:
            return dispatcher
        files = dependencies(fn) | {os.path.abspath(m.__file__) for m in modules}
        dispatcher._cache = _DependentCache(dispatcher.py_func, files)
        return dispatcher

    return wrap


class _DependentCache(caching.FunctionCache):
    """numba's function cache with the source stamp of several files instead of one."""

    def __init__(self, py_func, files):
        super().__init__(py_func)
        self.files = frozenset(files)
        self._cache_file = caching.IndexDataCacheFile(cache_path=self._cache_path,
                                                      filename_base=self._impl.filename_base,
                                                      source_stamp=source_stamp(self.files))


if config.DISABLE_JIT:
    def borrow(array):
        """The array itself (nothing is counted in plain Python)."""
        return array
else:
    @intrinsic
    def borrow(typingctx, array):
        """The same array (data, shape, strides) without its owner: no reference counting on it or its views."""

        def codegen(context, builder, signature, args):
            source = make_array(signature.args[0])(context, builder, value=args[0])
            view = make_array(signature.return_type)(context, builder)
            view.meminfo = cgutils.get_null_value(view.meminfo.type)
            view.parent = cgutils.get_null_value(view.parent.type)
            for field in ("nitems", "itemsize", "data", "shape", "strides"):
                setattr(view, field, getattr(source, field))
            return view._getvalue()

        return array(array), codegen
