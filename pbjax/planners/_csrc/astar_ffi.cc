// A* on occupancy grids as an XLA FFI handler for the CPU (pbjax.planners.astar).
//
// One call plans a whole batch: occupancy bool[B, *S], start and goal int32[B, nd] (S = (H, W)
// or (D, H, W)). Every problem is a sequential binary-heap A* with the same search as the JAX
// kernel in astar.py, step for step:
//
// - Movement model of pbjax.moves: moves in lexicographic order of their offsets in
//   {-1, 0, 1}^nd with at most 1 / 2 / 3 non-zero components (4 / 8 in 2D, 6 / 18 / 26 in 3D);
//   without corner cutting a move needs every cell of its sub-box free, with it only the
//   target; outside the map is blocked. Step cost float32(Euclidean length), or 1.
// - Heuristic: the float32 expression of astar.heuristic, evaluated in the same order (this
//   file is compiled with -ffp-contract=off so no multiply-add is fused); with the attribute
//   heuristic=false it is 0, and the search is Dijkstra's from the start (pbjax.planners.dijkstra),
//   run on a bucket queue instead of the heap (see SolveOne): the same costs and closed set as
//   the heap with h = 0 (where two parents give a cell exactly the same cost, either may be kept).
// - g accumulates in float32; f = g + h in float32; a cell is reopened never (consistent h);
//   a shorter path to an open cell lowers its key (here: a new heap entry; the old one is
//   skipped when popped).
// - Pop order: lowest f, then lowest h, then lowest flat cell index. The search stops when
//   the goal is popped (it counts as an expansion) or the open set is empty.
//
// Outputs: path float32[B, L, nd] (start to goal, padded with the goal; all start when there is
// no path), path_len int32[B] (0 = none, or it needed more than L cells), visited bool[B, *S]
// (the closed set), expansions int32[B] (its size), cost float32[B] (g of the goal, inf when
// there is no path), truncated bool[B] (found, but longer than L).
//
// A second target, pbjax_astar_trace, runs the same search and adds one output: order int32[B, *S],
// the expansion step (0, 1, ...) at which each cell was settled, -1 for cells never settled (so
// order >= 0 is exactly visited and its maximum is expansions - 1). The plain target's outputs
// and code path are unchanged by it.
//
// Extra leading batch axes (from vmap with vmap_method="broadcast_all") are flattened into B.

#include <Python.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "ffi_module.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr uint8_t kFree = 1;
constexpr uint8_t kSeen = 2;    // g and parent hold a value
constexpr uint8_t kClosed = 4;

struct Entry {
  float f;
  float h;
  int32_t idx;
};

inline bool Before(const Entry& a, const Entry& b) {
  if (a.f != b.f) return a.f < b.f;
  if (a.h != b.h) return a.h < b.h;
  return a.idx < b.idx;
}

// Binary min-heap on (f, h, idx), storage reused across problems.
class Heap {
 public:
  void clear() { v_.clear(); }
  bool empty() const { return v_.empty(); }
  void push(Entry e) {
    size_t i = v_.size();
    v_.push_back(e);
    while (i > 0) {
      size_t p = (i - 1) >> 1;
      if (!Before(e, v_[p])) break;
      v_[i] = v_[p];
      i = p;
    }
    v_[i] = e;
  }
  Entry pop() {
    Entry top = v_[0];
    Entry last = v_.back();
    v_.pop_back();
    size_t n = v_.size();
    if (n > 0) {
      size_t i = 0;
      for (;;) {
        size_t c = 2 * i + 1;
        if (c >= n) break;
        if (c + 1 < n && Before(v_[c + 1], v_[c])) ++c;
        if (!Before(v_[c], last)) break;
        v_[i] = v_[c];
        i = c;
      }
      v_[i] = last;
    }
    return top;
  }

 private:
  std::vector<Entry> v_;
};

// Static geometry of one padded map (a blocked ring around S) and its move table.
template <int ND>
struct Geometry {
  int64_t dims[ND];     // S
  int64_t pdims[ND];    // S + 2
  int64_t pstride[ND];  // strides of the padded map
  int64_t cells = 1;    // prod(S)
  int64_t pcells = 1;   // prod(S + 2)
  int connectivity = 0;
  bool unit_cost = false;
  std::vector<int32_t> nbr;    // padded offsets of the 3^ND - 1 neighbourhood cells
  std::vector<int32_t> off;    // padded offset of every move
  std::vector<int8_t> mv;      // move k, axis a at mv[k * ND + a]
  std::vector<float> cost;     // step cost of every move
  std::vector<uint32_t> need;  // neighbourhood cells (bits into nbr) that move k needs free

  Geometry(const int64_t* s, int conn, bool corner_cutting, bool unit) : connectivity(conn), unit_cost(unit) {
    for (int a = 0; a < ND; ++a) {
      dims[a] = s[a];
      pdims[a] = s[a] + 2;
      cells *= dims[a];
      pcells *= pdims[a];
    }
    pstride[ND - 1] = 1;
    for (int a = ND - 2; a >= 0; --a) pstride[a] = pstride[a + 1] * pdims[a + 1];
    const int max_nonzero = (conn == 4 || conn == 6) ? 1 : (conn == 8 || conn == 18) ? 2 : 3;
    // every offset of {-1, 0, 1}^ND in lexicographic order (as itertools.product)
    int total = 1;
    for (int a = 0; a < ND; ++a) total *= 3;
    std::vector<std::array<int, ND>> all;
    for (int t = 0; t < total; ++t) {
      std::array<int, ND> d;
      int r = t;
      for (int a = ND - 1; a >= 0; --a) {
        d[a] = r % 3 - 1;
        r /= 3;
      }
      all.push_back(d);
    }
    auto flat = [&](const std::array<int, ND>& d) {
      int64_t o = 0;
      for (int a = 0; a < ND; ++a) o += d[a] * pstride[a];
      return static_cast<int32_t>(o);
    };
    std::vector<std::array<int, ND>> hood;
    for (const auto& d : all) {
      bool zero = true;
      for (int a = 0; a < ND; ++a) zero = zero && d[a] == 0;
      if (!zero) {
        hood.push_back(d);
        nbr.push_back(flat(d));
      }
    }
    auto hood_bit = [&](const std::array<int, ND>& d) -> uint32_t {
      for (size_t i = 0; i < hood.size(); ++i)
        if (hood[i] == d) return 1u << i;
      return 0;
    };
    for (const auto& d : hood) {
      int nz = 0;
      for (int a = 0; a < ND; ++a) nz += d[a] != 0;
      if (nz > max_nonzero) continue;
      off.push_back(flat(d));
      for (int a = 0; a < ND; ++a) mv.push_back(static_cast<int8_t>(d[a]));
      cost.push_back(unit ? 1.0f : static_cast<float>(std::sqrt(static_cast<double>(nz))));
      uint32_t m = 0;
      if (corner_cutting) {
        m = hood_bit(d);
      } else {
        // every cell of the sub-box spanned by the origin and d, except the origin
        for (const auto& c : hood) {
          bool inside = true;
          for (int a = 0; a < ND; ++a) inside = inside && (c[a] == 0 || c[a] == d[a]);
          if (inside) m |= hood_bit(c);
        }
      }
      need.push_back(m);
    }
  }

  // the heuristic of an offset (absolute values per axis), as astar.heuristic computes it
  inline float Heuristic(const int32_t* ad) const {
    if constexpr (ND == 2) {
      const float d0 = static_cast<float>(ad[0]), d1 = static_cast<float>(ad[1]);
      if (connectivity == 4) return d0 + d1;
      const float lo = std::min(d0, d1), hi = std::max(d0, d1);
      if (unit_cost) return hi;
      return (hi - lo) + kSqrt2 * lo;
    } else {
      float d[3] = {static_cast<float>(ad[0]), static_cast<float>(ad[1]), static_cast<float>(ad[2])};
      if (connectivity == 6) return (d[0] + d[1]) + d[2];
      std::sort(d, d + 3);
      if (unit_cost) {
        if (connectivity == 26) return d[2];
        return std::max(d[2], std::ceil(((d[0] + d[1]) + d[2]) / 2.0f));
      }
      return (kSqrt3 * d[0] + kSqrt2 * (d[1] - d[0])) + (d[2] - d[1]);
    }
  }

  static inline const float kSqrt2 = static_cast<float>(std::sqrt(2.0));
  static inline const float kSqrt3 = static_cast<float>(std::sqrt(3.0));
};

// Per-thread scratch, sized for one padded map and reused for every problem.
struct Scratch {
  std::vector<uint8_t> state;
  std::vector<float> g;
  std::vector<int8_t> parent;
  std::vector<int32_t> trace;
  Heap heap;
  std::vector<int32_t> bucket[3];  // Dijkstra: cells with floor(g) = k, k + 1, k + 2 (a ring)
  std::vector<std::pair<float, int32_t>> ordered;  // the goal's bucket, sorted by (g, cell)
};

struct Batch {
  const bool* occ;
  const int32_t* start;
  const int32_t* goal;
  float* path;
  int32_t* path_len;
  bool* visited;
  int32_t* expansions;
  float* cost;
  bool* truncated;
  int64_t max_len;
  bool heuristic;  // false: h = 0 (Dijkstra)
  int32_t* order = nullptr;  // the trace output, or none
};

template <int ND>
void SolveOne(const Geometry<ND>& geo, const Batch& io, int64_t b, Scratch& sc) {
  const int64_t cells = geo.cells, L = io.max_len, K = static_cast<int64_t>(geo.off.size());
  const int64_t nh = static_cast<int64_t>(geo.nbr.size());
  const bool* occ = io.occ + b * cells;
  const int32_t* s = io.start + b * ND;
  const int32_t* t = io.goal + b * ND;
  float* path = io.path + b * L * ND;
  bool* vis = io.visited + b * cells;
  std::memset(vis, 0, static_cast<size_t>(cells));
  int32_t* order = io.order ? io.order + b * cells : nullptr;
  if (order) std::fill(order, order + cells, int32_t{-1});

  // the padded free map: a blocked ring, so neighbours need no bounds checks
  uint8_t* state = sc.state.data();
  std::memset(state, 0, static_cast<size_t>(geo.pcells));
  if (ND == 2) {
    const int64_t H = geo.dims[0], W = geo.dims[1], PW = geo.pdims[1];
    for (int64_t r = 0; r < H; ++r) {
      const bool* row = occ + r * W;
      uint8_t* out = state + (r + 1) * PW + 1;
      for (int64_t c = 0; c < W; ++c) out[c] = row[c] ? 0 : kFree;
    }
  } else {
    const int64_t D = geo.dims[0], H = geo.dims[ND - 2], W = geo.dims[ND - 1];
    for (int64_t z = 0; z < D; ++z)
      for (int64_t r = 0; r < H; ++r) {
        const bool* row = occ + (z * H + r) * W;
        uint8_t* out = state + (z + 1) * geo.pstride[0] + (r + 1) * geo.pstride[ND - 2] + 1;
        for (int64_t c = 0; c < W; ++c) out[c] = row[c] ? 0 : kFree;
      }
  }

  auto inside = [&](const int32_t* p) {
    for (int a = 0; a < ND; ++a)
      if (p[a] < 0 || p[a] >= geo.dims[a]) return false;
    return true;
  };
  auto pflat = [&](const int32_t* p) {
    int64_t o = 0;
    for (int a = 0; a < ND; ++a) o += (static_cast<int64_t>(p[a]) + 1) * geo.pstride[a];
    return static_cast<int32_t>(o);
  };
  auto decode = [&](int32_t u, int32_t* p) {  // padded flat -> unpadded coordinates
    int64_t r = u;
    for (int a = 0; a < ND; ++a) {
      const int64_t q = r / geo.pstride[a];
      r -= q * geo.pstride[a];
      p[a] = static_cast<int32_t>(q) - 1;
    }
  };

  int64_t expansions = 0;
  bool found = false;
  int32_t sflat = 0, gflat = 0;
  if (inside(s) && inside(t)) {
    sflat = pflat(s);
    gflat = pflat(t);
  }
  if (inside(s) && inside(t) && (state[sflat] & kFree) && (state[gflat] & kFree)) {
    float* g = sc.g.data();
    int8_t* parent = sc.parent.data();
    int32_t ad[ND], cu[ND];
    // settles cell u: marks it closed and visited, counts it; true when u is the goal
    auto settle = [&](int32_t u) {
      state[u] |= kClosed;
      ++expansions;
      decode(u, cu);
      int64_t vi = 0;
      for (int a = 0; a < ND; ++a) vi = vi * geo.dims[a] + cu[a];
      vis[vi] = true;
      if (order) order[vi] = static_cast<int32_t>(expansions - 1);
      return u == gflat;
    };
    // relaxes the moves out of settled cell u; push(v, k, g) for each cell whose g it lowered
    auto expand = [&](int32_t u, auto&& push) {
      uint32_t mask = 0;
      for (int64_t i = 0; i < nh; ++i) mask |= static_cast<uint32_t>(state[u + geo.nbr[i]] & kFree) << i;
      const float gu = g[u];
      for (int64_t k = 0; k < K; ++k) {
        const uint32_t need = geo.need[k];
        if ((mask & need) != need) continue;
        const int32_t v = u + geo.off[k];
        const uint8_t sv = state[v];
        if (sv & kClosed) continue;
        const float ng = gu + geo.cost[k];
        if ((sv & kSeen) && !(ng < g[v])) continue;
        g[v] = ng;
        parent[v] = static_cast<int8_t>(k);
        state[v] = sv | kSeen;
        push(v, k, ng);
      }
    };
    if (!io.heuristic) {
      // Dijkstra on a bucket queue (Dial / Dinitz): bucket k holds the open cells with
      // floor(g) = k. Every step costs at least 1, so when bucket k is reached no cell of it
      // can still be lowered (a lower path would come through a cell with g < k, all settled)
      // and its cells may be settled in any order; new entries land in buckets k + 1 or
      // k + 2 (steps cost at most sqrt(3) < 2), so three buckets in a ring suffice. The heap
      // with h = 0 settles cells by (g, cell index); the closed set depends on that order only in
      // the goal's bucket (which cells come before the goal), and that one bucket is sorted.
      // Costs are the same float32 minima over the same settled predecessors; of two parents
      // that give a cell exactly the same cost the first settled is kept.
      for (auto& q : sc.bucket) q.clear();
      g[sflat] = 0.0f;
      state[sflat] |= kSeen;
      sc.bucket[0].push_back(sflat);
      int64_t pending = 1;
      for (int64_t k = 0; pending > 0 && !found; ++k) {
        std::vector<int32_t>& cur = sc.bucket[k % 3];
        const bool goal_here = (state[gflat] & kSeen) && static_cast<int64_t>(g[gflat]) == k;
        if (goal_here) {  // settle in heap order up to the goal, then stop
          sc.ordered.clear();
          for (int32_t u : cur)
            if (!(state[u] & kClosed)) sc.ordered.push_back({g[u], u});
          std::sort(sc.ordered.begin(), sc.ordered.end());
          for (const auto& e : sc.ordered) {
            if (state[e.second] & kClosed) continue;  // listed twice (lowered within the bucket)
            if (settle(e.second)) {
              found = true;
              break;
            }
          }
          break;
        }
        // index loop: settling a cell appends to other buckets only, never to this one
        for (size_t i = 0; i < cur.size(); ++i) {
          const int32_t u = cur[i];
          if (state[u] & kClosed) continue;  // left behind by a lowered key
          settle(u);
          expand(u, [&](int32_t v, int64_t, float ng) {
            sc.bucket[static_cast<int64_t>(ng) % 3].push_back(v);
            ++pending;
          });
        }
        pending -= static_cast<int64_t>(cur.size());
        cur.clear();
      }
    } else {
    Heap& heap = sc.heap;
    heap.clear();
    for (int a = 0; a < ND; ++a) ad[a] = std::abs(s[a] - t[a]);
    const float hs = geo.Heuristic(ad);
    g[sflat] = 0.0f;
    state[sflat] |= kSeen;
    heap.push({hs, hs, sflat});
    while (!heap.empty()) {
      const int32_t u = heap.pop().idx;
      if (state[u] & kClosed) continue;  // an entry left behind by a lowered key
      if (settle(u)) {
        found = true;
        break;
      }
      expand(u, [&](int32_t v, int64_t k, float ng) {
        for (int a = 0; a < ND; ++a) ad[a] = std::abs(cu[a] + geo.mv[k * ND + a] - t[a]);
        const float h = geo.Heuristic(ad);
        heap.push({ng + h, h, v});
      });
    }
    }
  }

  int64_t n = 0;
  bool complete = false;
  if (found) {
    int32_t* trace = sc.trace.data();
    const int64_t cap = static_cast<int64_t>(sc.trace.size());
    int32_t cur = gflat;
    while (n < L && n < cap) {
      trace[n++] = cur;
      if (cur == sflat) {
        complete = true;
        break;
      }
      cur -= geo.off[sc.parent[cur]];
    }
  }
  io.expansions[b] = static_cast<int32_t>(expansions);
  io.truncated[b] = found && !complete;
  if (complete) {
    io.path_len[b] = static_cast<int32_t>(n);
    io.cost[b] = sc.g[gflat];
    int32_t p[ND];
    for (int64_t i = 0; i < n; ++i) {
      decode(sc.trace[n - 1 - i], p);
      for (int a = 0; a < ND; ++a) path[i * ND + a] = static_cast<float>(p[a]);
    }
    for (int64_t i = n; i < L; ++i)
      for (int a = 0; a < ND; ++a) path[i * ND + a] = static_cast<float>(t[a]);
  } else {
    io.path_len[b] = 0;
    io.cost[b] = std::numeric_limits<float>::infinity();
    for (int64_t i = 0; i < L; ++i)
      for (int a = 0; a < ND; ++a) path[i * ND + a] = static_cast<float>(s[a]);
  }
}

template <int ND>
void SolveRange(const Geometry<ND>& geo, const Batch& io, int64_t lo, int64_t hi) {
  Scratch sc;
  sc.state.resize(static_cast<size_t>(geo.pcells));
  sc.g.resize(static_cast<size_t>(geo.pcells));
  sc.parent.resize(static_cast<size_t>(geo.pcells));
  sc.trace.resize(static_cast<size_t>(std::min<int64_t>(io.max_len, geo.cells)));
  for (int64_t b = lo; b < hi; ++b) SolveOne<ND>(geo, io, b, sc);
}

template <int ND>
void Solve(const int64_t* spatial, int64_t batch, const Batch& io, int64_t connectivity, bool corner_cutting,
           bool unit_cost, int64_t threads) {
  const Geometry<ND> geo(spatial, static_cast<int>(connectivity), corner_cutting, unit_cost);
  PbjaxSplit(batch, threads, [&geo, &io](int64_t lo, int64_t hi) { SolveRange<ND>(geo, io, lo, hi); });
}

ffi::Error Run(ffi::Buffer<ffi::PRED> occ, ffi::Buffer<ffi::S32> start, ffi::Buffer<ffi::S32> goal,
               ffi::ResultBuffer<ffi::F32> path, ffi::ResultBuffer<ffi::S32> path_len,
               ffi::ResultBuffer<ffi::PRED> visited, ffi::ResultBuffer<ffi::S32> expansions,
               ffi::ResultBuffer<ffi::F32> cost, ffi::ResultBuffer<ffi::PRED> truncated, int32_t* order,
               int64_t connectivity, bool corner_cutting, bool unit_cost, int64_t threads, bool heuristic) {
  const auto sd = start.dimensions(), od = occ.dimensions(), pd = path->dimensions();
  if (sd.size() < 1 || (sd.back() != 2 && sd.back() != 3))
    return ffi::Error::InvalidArgument("pbjax_astar: start must be int32[..., nd] with nd 2 or 3, got " + PbjaxDims(sd));
  const int64_t nd = sd.back(), lead = static_cast<int64_t>(sd.size()) - 1;
  if (!(goal.dimensions() == sd))
    return ffi::Error::InvalidArgument("pbjax_astar: goal " + PbjaxDims(goal.dimensions()) + " differs from start " + PbjaxDims(sd));
  if (static_cast<int64_t>(od.size()) != lead + nd)
    return ffi::Error::InvalidArgument("pbjax_astar: occupancy " + PbjaxDims(od) + " does not fit start " + PbjaxDims(sd));
  int64_t batch = 1;
  for (int64_t i = 0; i < lead; ++i) {
    if (od[i] != sd[i])
      return ffi::Error::InvalidArgument("pbjax_astar: occupancy " + PbjaxDims(od) + " and start " + PbjaxDims(sd) +
                                         " differ in their batch axes");
    batch *= sd[i];
  }
  const int64_t* spatial = od.begin() + lead;
  int64_t pcells = 1;
  for (int64_t a = 0; a < nd; ++a) {
    if (spatial[a] < 1) return ffi::Error::InvalidArgument("pbjax_astar: empty map " + PbjaxDims(od));
    pcells *= spatial[a] + 2;
  }
  if (pcells >= (int64_t{1} << 31))
    return ffi::Error::InvalidArgument("pbjax_astar: map " + PbjaxDims(od) + " has too many cells for int32 indices");
  if (static_cast<int64_t>(pd.size()) != lead + 2 || pd.back() != nd)
    return ffi::Error::InvalidArgument("pbjax_astar: path must be float32[..., L, nd], got " + PbjaxDims(pd));
  const bool ok_conn = nd == 2 ? (connectivity == 4 || connectivity == 8)
                               : (connectivity == 6 || connectivity == 18 || connectivity == 26);
  if (!ok_conn)
    return ffi::Error::InvalidArgument("pbjax_astar: connectivity " + std::to_string(connectivity) + " in " +
                                       std::to_string(nd) + "D");
  Batch io{occ.typed_data(),       start.typed_data(),      goal.typed_data(),       path->typed_data(),
           path_len->typed_data(), visited->typed_data(),   expansions->typed_data(), cost->typed_data(),
           truncated->typed_data(), pd[pd.size() - 2], heuristic, order};
  if (batch == 0) return ffi::Error::Success();
  if (nd == 2)
    Solve<2>(spatial, batch, io, connectivity, corner_cutting, unit_cost, threads);
  else
    Solve<3>(spatial, batch, io, connectivity, corner_cutting, unit_cost, threads);
  return ffi::Error::Success();
}

ffi::Error AstarImpl(ffi::Buffer<ffi::PRED> occ, ffi::Buffer<ffi::S32> start, ffi::Buffer<ffi::S32> goal,
                     ffi::ResultBuffer<ffi::F32> path, ffi::ResultBuffer<ffi::S32> path_len,
                     ffi::ResultBuffer<ffi::PRED> visited, ffi::ResultBuffer<ffi::S32> expansions,
                     ffi::ResultBuffer<ffi::F32> cost, ffi::ResultBuffer<ffi::PRED> truncated, int64_t connectivity,
                     bool corner_cutting, bool unit_cost, int64_t threads, bool heuristic) {
  return Run(occ, start, goal, path, path_len, visited, expansions, cost, truncated, nullptr, connectivity,
             corner_cutting, unit_cost, threads, heuristic);
}

ffi::Error AstarTraceImpl(ffi::Buffer<ffi::PRED> occ, ffi::Buffer<ffi::S32> start, ffi::Buffer<ffi::S32> goal,
                          ffi::ResultBuffer<ffi::F32> path, ffi::ResultBuffer<ffi::S32> path_len,
                          ffi::ResultBuffer<ffi::PRED> visited, ffi::ResultBuffer<ffi::S32> expansions,
                          ffi::ResultBuffer<ffi::F32> cost, ffi::ResultBuffer<ffi::PRED> truncated,
                          ffi::ResultBuffer<ffi::S32> order, int64_t connectivity, bool corner_cutting, bool unit_cost,
                          int64_t threads, bool heuristic) {
  if (!(order->dimensions() == occ.dimensions()))
    return ffi::Error::InvalidArgument("pbjax_astar_trace: order " + PbjaxDims(order->dimensions()) +
                                       " must have the occupancy's shape " + PbjaxDims(occ.dimensions()));
  return Run(occ, start, goal, path, path_len, visited, expansions, cost, truncated, order->typed_data(),
             connectivity, corner_cutting, unit_cost, threads, heuristic);
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(PbjaxAstar, AstarImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::PRED>>()   // occupancy
                                  .Arg<ffi::Buffer<ffi::S32>>()    // start
                                  .Arg<ffi::Buffer<ffi::S32>>()    // goal
                                  .Ret<ffi::Buffer<ffi::F32>>()    // path
                                  .Ret<ffi::Buffer<ffi::S32>>()    // path_len
                                  .Ret<ffi::Buffer<ffi::PRED>>()   // visited
                                  .Ret<ffi::Buffer<ffi::S32>>()    // expansions
                                  .Ret<ffi::Buffer<ffi::F32>>()    // cost
                                  .Ret<ffi::Buffer<ffi::PRED>>()   // truncated
                                  .Attr<int64_t>("connectivity")
                                  .Attr<bool>("corner_cutting")
                                  .Attr<bool>("unit_cost")
                                  .Attr<int64_t>("threads")
                                  .Attr<bool>("heuristic"));

XLA_FFI_DEFINE_HANDLER_SYMBOL(PbjaxAstarTrace, AstarTraceImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::PRED>>()   // occupancy
                                  .Arg<ffi::Buffer<ffi::S32>>()    // start
                                  .Arg<ffi::Buffer<ffi::S32>>()    // goal
                                  .Ret<ffi::Buffer<ffi::F32>>()    // path
                                  .Ret<ffi::Buffer<ffi::S32>>()    // path_len
                                  .Ret<ffi::Buffer<ffi::PRED>>()   // visited
                                  .Ret<ffi::Buffer<ffi::S32>>()    // expansions
                                  .Ret<ffi::Buffer<ffi::F32>>()    // cost
                                  .Ret<ffi::Buffer<ffi::PRED>>()   // truncated
                                  .Ret<ffi::Buffer<ffi::S32>>()    // order (the trace)
                                  .Attr<int64_t>("connectivity")
                                  .Attr<bool>("corner_cutting")
                                  .Attr<bool>("unit_cost")
                                  .Attr<int64_t>("threads")
                                  .Attr<bool>("heuristic"));

// The Python module: registrations() -> {target name: PyCapsule of the handler}.
static PyObject* Registrations(PyObject*, PyObject*) {
  return PbjaxRegistrations({{"pbjax_astar", reinterpret_cast<void*>(&PbjaxAstar)},
                             {"pbjax_astar_trace", reinterpret_cast<void*>(&PbjaxAstarTrace)}});
}

static PyMethodDef kMethods[] = {
    {"registrations", Registrations, METH_NOARGS, "FFI target name -> PyCapsule of its CPU handler."},
    {nullptr, nullptr, 0, nullptr}};

static PyModuleDef kModule = {PyModuleDef_HEAD_INIT, "_astar_ffi",
                              "Compiled A* for pbjax.planners.astar (an XLA FFI handler for the CPU).", -1, kMethods};

PyMODINIT_FUNC PyInit__astar_ffi(void) { return PbjaxCreateModule(&kModule); }
