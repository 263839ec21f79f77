// The Python side of pbjax's FFI extension modules: each exposes registrations() -> {target
// name: PyCapsule of its CPU handler} and the jaxlib version it was built against. Also the
// helpers every handler uses: a shape for error messages and the batch split over threads.

#pragma once

#include <Python.h>

#include <algorithm>
#include <cstdint>
#include <initializer_list>
#include <string>
#include <thread>
#include <utility>
#include <vector>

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

// "[d0, d1, ...]" of a shape (any sequence of integers, e.g. an ffi::Span<const int64_t>).
template <class Dims>
std::string PbjaxDims(const Dims& d) {
  std::string out = "[";
  for (size_t i = 0; i < d.size(); ++i) out += (i ? ", " : "") + std::to_string(d[i]);
  return out + "]";
}

// Calls range(lo, hi) on `threads` contiguous parts of [0, n) (at most n), one on this thread
// and the others on new ones, and waits for all: each problem is one job, so a result does not
// depend on the thread count.
template <class Range>
void PbjaxSplit(int64_t n, int64_t threads, const Range& range) {
  threads = std::max<int64_t>(1, std::min<int64_t>(threads, n));
  std::vector<std::thread> pool;
  for (int64_t i = 1; i < threads; ++i) pool.emplace_back(range, n * i / threads, n * (i + 1) / threads);
  range(0, n / threads);
  for (auto& th : pool) th.join();
}
