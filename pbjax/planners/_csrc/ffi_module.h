// The Python side of pbjax's FFI extension modules: each exposes registrations() -> {target
// name: PyCapsule of its CPU handler} and the jaxlib version it was built against.

#pragma once

#include <Python.h>

#include <initializer_list>
#include <utility>

#ifndef PBJAX_JAXLIB_VERSION
#define PBJAX_JAXLIB_VERSION "unknown"
#endif

// {name: PyCapsule(handler)} for the given FFI targets; nullptr with the Python error set.
inline PyObject* PbjaxRegistrations(std::initializer_list<std::pair<const char*, void*>> targets) {
  PyObject* d = PyDict_New();
  if (!d) return nullptr;
  for (const auto& t : targets) {
    PyObject* cap = PyCapsule_New(t.second, nullptr, nullptr);
    if (!cap || PyDict_SetItemString(d, t.first, cap) < 0) {
      Py_XDECREF(cap);
      Py_DECREF(d);
      return nullptr;
    }
    Py_DECREF(cap);
  }
  return d;
}

// The module of ``def`` with its ``jaxlib_version`` string; nullptr with the Python error set.
inline PyObject* PbjaxCreateModule(PyModuleDef* def) {
  PyObject* m = PyModule_Create(def);
  if (m && PyModule_AddStringConstant(m, "jaxlib_version", PBJAX_JAXLIB_VERSION) < 0) {
    Py_DECREF(m);
    return nullptr;
  }
  return m;
}
