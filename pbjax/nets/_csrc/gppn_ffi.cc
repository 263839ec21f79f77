// The GPPN recurrence (pbjax.nets.gppn.GPPN.infer) as an XLA FFI handler for the CPU.
//
// The convolutions before the loop (h0, c0, the map channels' part of the recurrence conv)
// and the policy head stay in JAX; this kernel runs the k steps of the convolutional LSTM
// with one input channel, the loop XLA spent nearly all of the forward pass in:
//
//   inp = fixed + sum_{taps t, channels j} w_taps[t, j] * h_j(s + offset(t))   (zeros off the map)
//   [i, f, o, u] = w_h . h(s) + w_x * inp + b
//   c = (sig(f) c + sig(i) tanh(u)) * keep;   h = sig(o) tanh(c)
//
// on tiles of 16 cells of a row, every gate of a unit in registers, the state double-buffered
// with a ring of zeros; a tile whose cells are all blocked (keep 0) holds zeros and is skipped,
// which makes the large walled-off parts of game maps nearly free. It equals the JAX loop up to float rounding (its own exp, fused
// multiply-adds, a division per update): a map's logits differ from JAX's by about 1e-5 of
// their range. One map is one job; the batch is split over `threads` threads, so the result
// does not depend on their number. x86-64 CPUs with AVX2 and FMA run a copy compiled for them;
// elsewhere a generic copy runs, about 3x slower than XLA's loop, so impl="auto" skips it.
//
// Inputs: h0, c0 float32[B, n, H, W]; fixed, keep float32[B, H, W]; w_all float32[4n + F*F, n]
// (rows: the gates' weights on h, then the conv's per-tap weights on h); w_x, b float32[4n].
// Outputs: h, c float32[B, n, H, W]. Attributes: k (steps), threads, skip_blocked (nonzero:
// skip the all-blocked tiles; zero computes them too, with the same result: for benchmarks).

#include <Python.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "../../planners/_csrc/ffi_module.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr int64_t kTile = 16;    // cells per tile: two vectors of 8
constexpr float kClamp = 29.0f;  // exp's argument range

struct Job {
  int64_t n, H, W, F, k;
  bool skip;  // skip the tiles whose cells are all blocked
  const float *h0, *c0, *fixed, *keep, *w_all, *w_x, *b;
  float *h_out, *c_out;
};

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define PBJAX_GPPN_AVX2 1
#pragma GCC push_options
#pragma GCC target("avx2,fma")
namespace avx2 {
#include "gppn_kernel.inc"
}  // namespace avx2
#pragma GCC pop_options
#endif

namespace generic {
#include "gppn_kernel.inc"
}  // namespace generic

// Whether this CPU runs the copy compiled for AVX2 and FMA (the generic one is slower than
// XLA's loop, so pbjax.nets.gppn uses it only when asked to).
bool Fast() {
#ifdef PBJAX_GPPN_AVX2
  static const bool fast = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return fast;
#else
  return false;
#endif
}

void RunMap(const Job& job, int64_t m) {
#ifdef PBJAX_GPPN_AVX2
  if (Fast()) return avx2::OneMap(job, m);
#endif
  generic::OneMap(job, m);
}

ffi::Error GppnImpl(ffi::Buffer<ffi::F32> h0, ffi::Buffer<ffi::F32> c0, ffi::Buffer<ffi::F32> fixed, ffi::Buffer<ffi::F32> keep,
                    ffi::Buffer<ffi::F32> w_all, ffi::Buffer<ffi::F32> w_x, ffi::Buffer<ffi::F32> b,
                    ffi::ResultBuffer<ffi::F32> h, ffi::ResultBuffer<ffi::F32> c, int64_t k, int64_t threads,
                    int64_t skip_blocked) {
  const auto d = h0.dimensions();
  if (d.size() != 4) return ffi::Error::InvalidArgument("pbjax_gppn: h0 must be float32[B, n, H, W], got " + PbjaxDims(d));
  const int64_t B = d[0], n = d[1], H = d[2], W = d[3];
  auto same = [](ffi::Span<const int64_t> a, std::initializer_list<int64_t> want) {
    return a.size() == want.size() && std::equal(a.begin(), a.end(), want.begin());
  };
  if (!same(c0.dimensions(), {B, n, H, W}) || !same(fixed.dimensions(), {B, H, W}) || !same(keep.dimensions(), {B, H, W}) ||
      !same(w_x.dimensions(), {4 * n}) || !same(b.dimensions(), {4 * n}))
    return ffi::Error::InvalidArgument("pbjax_gppn: c0, fixed, keep, w_x or b does not fit h0 " + PbjaxDims(d));
  const auto wd = w_all.dimensions();
  int64_t F = 1;
  while (wd.size() == 2 && 4 * n + (F + 2) * (F + 2) <= wd[0]) F += 2;
  if (!(wd.size() == 2 && wd[1] == n && wd[0] == 4 * n + F * F))
    return ffi::Error::InvalidArgument("pbjax_gppn: w_all must be float32[4n + F*F, n] with F odd, got " + PbjaxDims(wd) + " for n " +
                                       std::to_string(n));
  if (k < 0) return ffi::Error::InvalidArgument("pbjax_gppn: k must be >= 0, got " + std::to_string(k));
  const Job job{n, H, W, F, k, skip_blocked != 0, h0.typed_data(), c0.typed_data(), fixed.typed_data(), keep.typed_data(), w_all.typed_data(),
                w_x.typed_data(), b.typed_data(), h->typed_data(), c->typed_data()};
  if (B == 0) return ffi::Error::Success();
  PbjaxSplit(B, threads, [&job](int64_t lo, int64_t hi) {
    for (int64_t m = lo; m < hi; ++m) RunMap(job, m);
  });
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(PbjaxGppn, GppnImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()  // h0
                                  .Arg<ffi::Buffer<ffi::F32>>()  // c0
                                  .Arg<ffi::Buffer<ffi::F32>>()  // fixed
                                  .Arg<ffi::Buffer<ffi::F32>>()  // keep
                                  .Arg<ffi::Buffer<ffi::F32>>()  // w_all
                                  .Arg<ffi::Buffer<ffi::F32>>()  // w_x
                                  .Arg<ffi::Buffer<ffi::F32>>()  // b
                                  .Ret<ffi::Buffer<ffi::F32>>()  // h
                                  .Ret<ffi::Buffer<ffi::F32>>()  // c
                                  .Attr<int64_t>("k")
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("skip_blocked"));

static PyObject* Registrations(PyObject*, PyObject*) {
  return PbjaxRegistrations({{"pbjax_gppn", reinterpret_cast<void*>(&PbjaxGppn)}});
}

static PyObject* FastPy(PyObject*, PyObject*) { return PyBool_FromLong(Fast()); }

static PyMethodDef kMethods[] = {
    {"registrations", Registrations, METH_NOARGS, "FFI target name -> PyCapsule of its CPU handler."},
    {"fast", FastPy, METH_NOARGS, "Whether this CPU runs the kernel's AVX2+FMA copy (else a generic, slower one)."},
    {nullptr, nullptr, 0, nullptr}};

static PyModuleDef kModule = {PyModuleDef_HEAD_INIT, "_gppn_ffi",
                              "The GPPN recurrence for pbjax.nets.gppn (an XLA FFI handler for the CPU).", -1, kMethods};

PyMODINIT_FUNC PyInit__gppn_ffi(void) { return PbjaxCreateModule(&kModule); }
