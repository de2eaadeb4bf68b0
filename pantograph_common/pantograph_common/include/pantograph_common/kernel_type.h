/* The Python type and module boilerplate of the compiled per-tick kernels (pantograph_control's
 * _ccore.c and _cmpc.c, pantograph_sim's _cplant.c): a kernel type is a garbage-collected object
 * made by its __init__ (KERNEL_TYPE, KERNEL_REFERENCES, kernel_dealloc), a kernel module holds kernel types and
 * nothing else (KERNEL_MODULE, kernel_module). Include <Python.h> and <numpy/arrayobject.h>
 * first; the include folder is pantograph_common.get_include().
 */
#ifndef PANTOGRAPH_COMMON_KERNEL_TYPE_H
#define PANTOGRAPH_COMMON_KERNEL_TYPE_H

#include <string.h>

/* The static PyTypeObject of kernel type T: T is the C struct, whose functions T_init,
 * T_dealloc, T_traverse, T_clear and table T_methods the file defines. */
#define KERNEL_TYPE(T, dotted_name, doc)                                                           \
    {                                                                                              \
        PyVarObject_HEAD_INIT(NULL, 0)                                                             \
        .tp_name = dotted_name,                                                                    \
        .tp_basicsize = sizeof(T),                                                                 \
        .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,                                       \
        .tp_doc = doc,                                                                             \
        .tp_new = PyType_GenericNew,                                                               \
        .tp_init = (initproc)T##_init,                                                             \
        .tp_dealloc = (destructor)T##_dealloc,                                                     \
        .tp_traverse = (traverseproc)T##_traverse,                                                 \
        .tp_clear = (inquiry)T##_clear,                                                            \
        .tp_methods = T##_methods,                                                                 \
    }

/* T_traverse and T_clear of kernel type T over its Python references, listed as addresses of
 * PyObject * members of self (e.g. &self->owner, &self->arrays), visited and cleared in that
 * order. */
#define KERNEL_REFERENCES(T, ...)                                                                  \
    static int T##_traverse(T *self, visitproc visit, void *arg)                                   \
    {                                                                                              \
        PyObject **refs[] = {__VA_ARGS__};                                                         \
        for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++)                                  \
            Py_VISIT(*refs[i]);                                                                    \
        return 0;                                                                                  \
    }                                                                                              \
    static int T##_clear(T *self)                                                                  \
    {                                                                                              \
        PyObject **refs[] = {__VA_ARGS__};                                                         \
        for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++)                                  \
            Py_CLEAR(*refs[i]);                                                                    \
        return 0;                                                                                  \
    }

/* A kernel type's tp_dealloc, once the type's own buffers are freed: the object untracked, its
 * references dropped by its tp_clear, its memory freed. */
static inline void kernel_dealloc(PyObject *self)
{
    PyObject_GC_UnTrack(self);
    Py_TYPE(self)->tp_clear(self);
    Py_TYPE(self)->tp_free(self);
}

/* The body of a kernel module's PyInit_: numpy's C API imported, the n types readied and added
 * to the module under the last part of their tp_name. A new reference to the module, or NULL
 * with an exception set. */
static inline PyObject *kernel_module(PyModuleDef *def, PyTypeObject *const *types, int n)
{
    import_array();
    for (int i = 0; i < n; i++)
        if (PyType_Ready(types[i]) < 0)
            return NULL;
    PyObject *m = PyModule_Create(def);
    if (!m)
        return NULL;
    for (int i = 0; i < n; i++) {
        const char *name = strrchr(types[i]->tp_name, '.') + 1;
        Py_INCREF(types[i]);
        if (PyModule_AddObject(m, name, (PyObject *)types[i]) < 0) {
            Py_DECREF(types[i]);
            Py_DECREF(m);
            return NULL;
        }
    }
    return m;
}

/* The kernel module `name` (a C identifier, e.g. _cplant) with docstring doc, holding the types
 * listed after it (pointers to their PyTypeObjects): its PyModuleDef and PyInit_<name>. */
#define KERNEL_MODULE(name, doc, ...)                                                              \
    static struct PyModuleDef name##_module = {PyModuleDef_HEAD_INIT, #name, doc, -1, NULL};       \
    PyMODINIT_FUNC PyInit_##name(void)                                                             \
    {                                                                                              \
        PyTypeObject *const types[] = {__VA_ARGS__};                                               \
        return kernel_module(&name##_module, types, (int)(sizeof types / sizeof types[0]));        \
    }

#endif /* PANTOGRAPH_COMMON_KERNEL_TYPE_H */
