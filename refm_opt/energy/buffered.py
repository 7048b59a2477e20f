"""CasADi Functions called on NumPy arrays without DM conversions (CasADi's buffer interface).

A plain call ``f(numpy_array)`` converts every input to a ``casadi.DM`` and
every output back, element by element: about 7 ms each way for the energy's
(4J, T) rotation matrix of a 240-frame window, more than evaluating some of
its terms. ``BufferedFunction`` binds the arrays' memory instead
(``Function.buffer``): inputs are read in place in column-major order (a
Fortran-ordered array or a transposed C array, such as
``energy.terms.clip_matrix``, costs no copy), outputs are written into fresh
NumPy arrays. The values are those of a plain call, bit for bit.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """``function(*arrays) -> [outputs]``, each output a (rows, cols) array. Inputs and outputs are dense,
    but for inputs with no nonzeros at all (the unused nominal outputs of a reverse-mode Function), which
    take None."""

    def __init__(self, function: ca.Function):
        self.function = function
        self._buffer, self._evaluate = function.buffer()
        n_in, n_out = function.n_in(), function.n_out()
        if not all(function.sparsity_in(i).is_dense() or function.nnz_in(i) == 0 for i in range(n_in)) or not all(
                function.sparsity_out(i).is_dense() for i in range(n_out)):
            raise ValueError(f"{function.name()}: BufferedFunction needs dense (or empty) inputs and dense outputs")
        self._sizes_in = [function.nnz_in(i) for i in range(n_in)]
        self._shapes_out = [(function.size1_out(i), function.size2_out(i)) for i in range(n_out)]

    def __call__(self, *args) -> list[np.ndarray]:
        if len(args) != len(self._sizes_in):
            raise TypeError(f"{self.function.name()} takes {len(self._sizes_in)} inputs, got {len(args)}")
        bound = []  # kept alive until the evaluation is done
        for i, (a, size) in enumerate(zip(args, self._sizes_in)):
            if size == 0 and a is None:
                continue
            flat = np.asarray(a, dtype=np.float64).ravel(order="F")  # a view when already column-major
            if flat.size != size:
                raise ValueError(f"{self.function.name()}: input {self.function.name_in(i)} has {flat.size} values, "
                                 f"expected {size}")
            self._buffer.set_arg(i, memoryview(flat))
            bound.append(flat)
        outputs = [np.empty(r * c) for r, c in self._shapes_out]
        for i, out in enumerate(outputs):
            self._buffer.set_res(i, memoryview(out))
        self._evaluate()
        if self._buffer.ret() != 0:
            raise RuntimeError(f"CasADi function {self.function.name()} failed (return code {self._buffer.ret()})")
        return [out.reshape(shape, order="F") for out, shape in zip(outputs, self._shapes_out)]
