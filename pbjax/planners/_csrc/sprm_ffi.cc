// sPRM's roadmap and query as an XLA FFI handler for the CPU (pbjax.planners.sprm_jax).
//
// The sampling stays in JAX; this kernel takes each problem's vertices (start, goal, samples)
// and connection radius and does what sprm_jax._roadmap and _finish do, with the same float32
// arithmetic (compiled with -ffp-contract=off), so the roadmap and the path are the same:
//
// - candidate pairs: both vertices valid and d = sqrt(sum_k (q_k - p_k)^2) <= radius (the sum
//   in axis order), found by scanning the vertices sorted along axis 0;
// - edge check: pbjax.grid.supercover.segment_blocked(..., ends=False), the supercover rule
//   of eval (each boundary crossing touches the two cells it separates times the cells within
//   0.5 + EPS of the crossing point on the other axes; cells outside the map are blocked);
// - query: Dijkstra from vertex 0 until vertex 1 is settled, settling by (distance, index) and
//   replacing a parent only on a strictly shorter distance, as the dense Dijkstra does.
//
// Inputs: occupancy bool[B, *S], vertices float32[B, V, nd], valid bool[B, V], radius
// float32[B]. Outputs: rev float32[B, V, nd] (the path from the goal back to the start, the
// rest zeros), count int32[B] (its waypoints; 0 when the goal is not reached), cost float32[B]
// (inf when not reached), candidates int32[B], edges int32[B] (free candidate pairs).

#include <Python.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numeric>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "ffi_module.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr float kEps = 1e-5f;  // pbjax.grid.supercover.EPS

struct Map {
  const bool* occ;
  int64_t dims[3];
  int nd;
  // blocked, or outside the map
  bool Blocked(const int32_t* c) const {
    int64_t o = 0;
    for (int a = 0; a < nd; ++a) {
      if (c[a] < 0 || c[a] >= dims[a]) return true;
      o = o * dims[a] + c[a];
    }
    return occ[o];
  }
};

// round half to even, as jnp.round
inline float RoundEven(float x) { return std::nearbyint(x); }

// segment_blocked(a, b, ends=False): any crossing of a cell boundary touching a blocked cell
bool SegmentBlocked(const Map& m, const float* a, const float* b) {
  const int nd = m.nd;
  for (int k = 0; k < nd; ++k) {
    const bool swap = b[k] < a[k];
    const float* lo = swap ? b : a;
    const float* hi = swap ? a : b;
    const float dk = hi[k] - lo[k];
    if (!(dk > 0.0f)) continue;
    float slope[3];
    for (int j = 0; j < nd; ++j) slope[j] = (hi[j] - lo[j]) / dk;
    const float x0 = std::ceil((lo[k] - 0.5f) - kEps) + 0.5f;
    for (int s = 0;; ++s) {
      const float x = x0 + static_cast<float>(s);
      if (x > hi[k]) break;
      if (!(x >= lo[k])) continue;
      const int32_t h = static_cast<int32_t>(x - 0.5f);
      // the other axes: the cell range within 0.5 + EPS of the crossing point
      int32_t base[3], span[3];
      for (int j = 0; j < nd; ++j) {
        if (j == k) {
          base[j] = h;
          span[j] = 1;  // cells h and h + 1
          continue;
        }
        const float p = lo[j] + (x - lo[k]) * slope[j];
        const float r = p + 0.5f;
        const float f = RoundEven(r);
        const bool on = std::fabs(r - f) <= kEps;
        base[j] = on ? static_cast<int32_t>(f - 1.0f) : static_cast<int32_t>(std::floor(r));
        span[j] = on ? 1 : 0;
      }
      int32_t c[3];
      const int n = 1 << nd;
      for (int corner = 0; corner < n; ++corner) {
        bool use = true;
        for (int j = 0; j < nd; ++j) {
          const int bit = (corner >> j) & 1;
          if (bit > span[j]) {
            use = false;
            break;
          }
          c[j] = base[j] + bit;
        }
        if (use && m.Blocked(c)) return true;
      }
    }
  }
  return false;
}

struct Edge {
  int32_t to;
  float w;
};

struct HeapEntry {
  float d;
  int32_t v;
  bool operator>(const HeapEntry& o) const { return d != o.d ? d > o.d : v > o.v; }
};

struct Io {
  const bool* occ;
  const float* verts;
  const bool* valid;
  const float* radius;
  float* rev;
  int32_t* count;
  float* cost;
  int32_t* candidates;
  int32_t* edges;
  int64_t dims[3];
  int nd;
  int64_t cells;
  int64_t v;
};

struct Scratch {
  std::vector<int32_t> order;
  std::vector<std::vector<Edge>> adj;
  std::vector<float> dist;
  std::vector<int32_t> parent;
  std::vector<uint8_t> done;
  std::vector<HeapEntry> heap;
};

void SolveOne(const Io& io, int64_t b, Scratch& sc) {
  const int nd = io.nd;
  const int64_t V = io.v;
  const float* P = io.verts + b * V * nd;
  const bool* valid = io.valid + b * V;
  const float r = io.radius[b];
  Map m{io.occ + b * io.cells, {io.dims[0], io.dims[1], io.dims[2]}, nd};

  sc.order.clear();
  for (int32_t i = 0; i < V; ++i)
    if (valid[i]) sc.order.push_back(i);
  std::stable_sort(sc.order.begin(), sc.order.end(), [&](int32_t x, int32_t y) { return P[x * nd] < P[y * nd]; });
  sc.adj.resize(static_cast<size_t>(V));
  for (auto& e : sc.adj) e.clear();
  int64_t ncand = 0, nedge = 0;
  const size_t nv = sc.order.size();
  for (size_t ii = 0; ii < nv; ++ii) {
    const int32_t i = sc.order[ii];
    const float* p = P + i * nd;
    for (size_t jj = ii + 1; jj < nv; ++jj) {
      const int32_t j = sc.order[jj];
      const float* q = P + j * nd;
      if (q[0] - p[0] > r) break;  // sorted on axis 0: no later vertex is within r
      float s = 0.0f;
      for (int a = 0; a < nd; ++a) {
        const float d = q[a] - p[a];
        s = s + d * d;
      }
      const float d = std::sqrt(s);
      if (!(d <= r)) continue;
      ++ncand;
      if (SegmentBlocked(m, p, q)) continue;
      ++nedge;
      sc.adj[i].push_back({j, d});
      sc.adj[j].push_back({i, d});
    }
  }

  // Dijkstra from 0 until 1 is settled
  sc.dist.assign(static_cast<size_t>(V), std::numeric_limits<float>::infinity());
  sc.parent.assign(static_cast<size_t>(V), -1);
  sc.done.assign(static_cast<size_t>(V), 0);
  auto& heap = sc.heap;
  heap.clear();
  const auto cmp = std::greater<HeapEntry>();
  sc.dist[0] = 0.0f;
  heap.push_back({0.0f, 0});
  while (!heap.empty()) {
    std::pop_heap(heap.begin(), heap.end(), cmp);
    const HeapEntry e = heap.back();
    heap.pop_back();
    if (sc.done[e.v] || e.d != sc.dist[e.v]) continue;
    sc.done[e.v] = 1;
    if (e.v == 1) break;
    for (const Edge& ed : sc.adj[e.v]) {
      if (sc.done[ed.to]) continue;
      const float alt = e.d + ed.w;
      if (alt < sc.dist[ed.to]) {
        sc.dist[ed.to] = alt;
        sc.parent[ed.to] = e.v;
        heap.push_back({alt, ed.to});
        std::push_heap(heap.begin(), heap.end(), cmp);
      }
    }
  }
  float* rev = io.rev + b * V * nd;
  std::memset(rev, 0, sizeof(float) * static_cast<size_t>(V * nd));
  int32_t k = 0;
  for (int32_t node = 1; node >= 0 && k < V; node = sc.parent[node], ++k)
    for (int a = 0; a < nd; ++a) rev[k * nd + a] = P[node * nd + a];
  const bool reached = std::isfinite(sc.dist[1]);
  io.count[b] = reached ? k : 0;
  io.cost[b] = sc.dist[1];
  io.candidates[b] = static_cast<int32_t>(ncand);
  io.edges[b] = static_cast<int32_t>(nedge);
}

void SolveRange(const Io& io, int64_t lo, int64_t hi) {
  Scratch sc;
  for (int64_t b = lo; b < hi; ++b) SolveOne(io, b, sc);
}

ffi::Error SprmImpl(ffi::Buffer<ffi::PRED> occ, ffi::Buffer<ffi::F32> verts, ffi::Buffer<ffi::PRED> valid,
                    ffi::Buffer<ffi::F32> radius, ffi::ResultBuffer<ffi::F32> rev, ffi::ResultBuffer<ffi::S32> count,
                    ffi::ResultBuffer<ffi::F32> cost, ffi::ResultBuffer<ffi::S32> candidates,
                    ffi::ResultBuffer<ffi::S32> edges, int64_t threads) {
  const auto vd = verts.dimensions(), od = occ.dimensions();
  if (vd.size() != 3 || (vd[2] != 2 && vd[2] != 3))
    return ffi::Error::InvalidArgument("pbjax_sprm: vertices must be float32[B, V, nd] with nd 2 or 3, got " + PbjaxDims(vd));
  const int64_t B = vd[0], V = vd[1], nd = vd[2];
  if (static_cast<int64_t>(od.size()) != 1 + nd || od[0] != B)
    return ffi::Error::InvalidArgument("pbjax_sprm: occupancy " + PbjaxDims(od) + " does not fit vertices " + PbjaxDims(vd));
  if (!(valid.dimensions().size() == 2 && valid.dimensions()[0] == B && valid.dimensions()[1] == V))
    return ffi::Error::InvalidArgument("pbjax_sprm: valid " + PbjaxDims(valid.dimensions()) + " does not fit vertices " + PbjaxDims(vd));
  if (V < 2) return ffi::Error::InvalidArgument("pbjax_sprm: need at least start and goal, got " + PbjaxDims(vd));
  Io io{occ.typed_data(), verts.typed_data(), valid.typed_data(), radius.typed_data(), rev->typed_data(),
        count->typed_data(), cost->typed_data(), candidates->typed_data(), edges->typed_data(),
        {1, 1, 1}, static_cast<int>(nd), 1, V};
  for (int64_t a = 0; a < nd; ++a) {
    io.dims[a] = od[1 + a];
    io.cells *= od[1 + a];
  }
  if (B == 0) return ffi::Error::Success();
  PbjaxSplit(B, threads, [&io](int64_t lo, int64_t hi) { SolveRange(io, lo, hi); });
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(PbjaxSprm, SprmImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // occupancy
                                  .Arg<ffi::Buffer<ffi::F32>>()   // vertices
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // valid
                                  .Arg<ffi::Buffer<ffi::F32>>()   // radius
                                  .Ret<ffi::Buffer<ffi::F32>>()   // rev
                                  .Ret<ffi::Buffer<ffi::S32>>()   // count
                                  .Ret<ffi::Buffer<ffi::F32>>()   // cost
                                  .Ret<ffi::Buffer<ffi::S32>>()   // candidates
                                  .Ret<ffi::Buffer<ffi::S32>>()   // edges
                                  .Attr<int64_t>("threads"));

// The Python module: registrations() -> {target name: PyCapsule of the handler}.
static PyObject* Registrations(PyObject*, PyObject*) {
  return PbjaxRegistrations({{"pbjax_sprm", reinterpret_cast<void*>(&PbjaxSprm)}});
}

static PyMethodDef kMethods[] = {
    {"registrations", Registrations, METH_NOARGS, "FFI target name -> PyCapsule of its CPU handler."},
    {nullptr, nullptr, 0, nullptr}};

static PyModuleDef kModule = {PyModuleDef_HEAD_INIT, "_sprm_ffi",
                              "sPRM roadmap and query for pbjax.planners.sprm_jax (an XLA FFI handler for the CPU).", -1,
                              kMethods};

PyMODINIT_FUNC PyInit__sprm_ffi(void) { return PbjaxCreateModule(&kModule); }
