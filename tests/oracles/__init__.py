"""Independent formulas the compiled kernels are checked against: numpy, batched, written from the paper.

Imported by the tests only, never by the package.  Each oracle is written the plain way (array
expressions, matrix products, a linear solve) rather than in a kernel's operation order, so a
test that holds a kernel to its oracle within the rounding of the method checks the maths,
not a copy of the code.
"""
