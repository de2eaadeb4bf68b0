/* Two doubles from a Python argument, for the compiled per-tick kernels (pantograph_control's
 * _ccore.c and _cmpc.c, pantograph_sim's _cplant.c): the common cases -- a (2,) float64 ndarray, a
 * tuple or list of two exact floats -- read without the numpy / Python dispatch of the reference
 * code; anything else returns 0 and the caller takes the Python path, which checks and converts
 * it. Include <Python.h> and <numpy/arrayobject.h> first; the include folder is
 * pantograph_common.get_include().
 */
#ifndef PANTOGRAPH_COMMON_FAST_PAIR_H
#define PANTOGRAPH_COMMON_FAST_PAIR_H

/* A (2,) float64 ndarray or a tuple/list of two exact floats: 1 if so, 0 for the Python path. */
static inline int fast_pair(PyObject *o, double *a, double *b)
{
    if (PyArray_CheckExact(o)) {
        PyArrayObject *arr = (PyArrayObject *)o;
        if (PyArray_NDIM(arr) == 1 && PyArray_DIM(arr, 0) == 2 && PyArray_TYPE(arr) == NPY_DOUBLE) {
            char *p = PyArray_BYTES(arr);
            npy_intp s = PyArray_STRIDE(arr, 0);
            *a = *(double *)p;
            *b = *(double *)(p + s);
            return 1;
        }
        return 0;
    }
    if ((PyTuple_CheckExact(o) && PyTuple_GET_SIZE(o) == 2) || (PyList_CheckExact(o) && PyList_GET_SIZE(o) == 2)) {
        PyObject *x = PySequence_Fast_GET_ITEM(o, 0), *y = PySequence_Fast_GET_ITEM(o, 1);
        if (PyFloat_CheckExact(x) && PyFloat_CheckExact(y)) {
            *a = PyFloat_AS_DOUBLE(x);
            *b = PyFloat_AS_DOUBLE(y);
            return 1;
        }
    }
    return 0;
}

/* fast_pair, or an exact float for both joints. */
static inline int fast_pair_or_scalar(PyObject *o, double *a, double *b)
{
    if (fast_pair(o, a, b))
        return 1;
    if (PyFloat_CheckExact(o)) {
        *a = *b = PyFloat_AS_DOUBLE(o);
        return 1;
    }
    return 0;
}

#endif /* PANTOGRAPH_COMMON_FAST_PAIR_H */
