# Declarations only (the code is radio/error_model.py): compiled, a receiver's error channel
# and its uniform streams are extension types with C fields, and a frame's BER is C
# arithmetic. Pure Python ignores this file.
cimport cython

cdef class _UniformBlock:
    cdef public object _rng, _block
    cdef public Py_ssize_t _size, _at, _end

cdef class _SetAsideUniforms:
    cdef public object _rng, _ahead
    cdef public Py_ssize_t _block, _left

cdef class BitErrorChannel:
    cdef public object _rng, _uniform
    cdef public _UniformBlock _uniforms
    cdef public double _ebn0_per_sinr

    @cython.locals(ber=double, pmf=double, u=double)
    cpdef errors_at(self, nbits, sinr)

cdef class OqpskErrorChannel:
    cdef public object _rng, _uniform
    cdef public _UniformBlock _uniforms

    @cython.locals(ber=double, pmf=double, u=double)
    cpdef errors_at(self, nbits, sinr)
