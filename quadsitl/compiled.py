"""What the numba-compiled kernels share: `borrow`, which makes their array arguments free to pass around.

numba counts references to every array it passes: each call of a compiled helper, each view taken, adds an atomic
increment and decrement on the array's owner (NRT_incref / NRT_decref). In the plant's RK4 loop, with its fifteen
arrays per derivative, those were three quarters of the step's time (measured with perf). A kernel entry point
borrows its arguments once: the views it passes on carry no owner, so the counting costs a null test. The caller
holds the real arrays for the whole call, which is what makes the borrowing safe; a borrowed array must never be
returned or stored.
"""

from __future__ import annotations

from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array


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
