// The GPPN recurrence on one map (included by gppn_ffi.cc once per instruction set, inside a
// namespace). See gppn_ffi.cc for what it computes.

typedef float v8 __attribute__((vector_size(32)));
typedef int32_t v8i __attribute__((vector_size(32)));
#define PBJAX_AI static inline __attribute__((always_inline))

PBJAX_AI v8 splat(float a) { return v8{a, a, a, a, a, a, a, a}; }
PBJAX_AI v8 load(const float* p) {
  v8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
PBJAX_AI void store(float* p, v8 v) { std::memcpy(p, &v, sizeof v); }

// e^x for x clamped to [-kClamp, kClamp]: Cephes expf's range reduction and polynomial
// (relative error about 2e-7). The clamp keeps a product of three (1 + e^x) finite.
PBJAX_AI v8 vexp(v8 x) {
  x = x < -kClamp ? splat(-kClamp) : x;
  x = x > kClamp ? splat(kClamp) : x;
  const v8 magic = splat(12582912.0f);  // 1.5 * 2^23: adding and subtracting it rounds to an integer
  const v8 n = (x * splat(1.44269504088896341f) + magic) - magic;
  const v8 r = x - n * splat(0.693359375f) - n * splat(-2.12194440e-4f);
  v8 p = splat(1.9875691500e-4f);
  p = p * r + splat(1.3981999507e-3f);
  p = p * r + splat(8.3334519073e-3f);
  p = p * r + splat(4.1665795894e-2f);
  p = p * r + splat(1.6666665459e-1f);
  p = p * r + splat(5.0000001201e-1f);
  p = p * r * r + r + splat(1.0f);
  const v8i e = (__builtin_convertvector(n, v8i) + 127) << 23;
  v8 s;
  std::memcpy(&s, &e, sizeof s);
  return p * s;
}

void OneMap(const Job& J, int64_t m) {
  const int64_t n = J.n, H = J.H, W = J.W, F = J.F, p = F / 2, T = F * F;
  const int64_t Wc = (W + kTile - 1) / kTile * kTile;  // the rows' cells, padded to whole tiles
  const int64_t Wp = Wc + 2 * p, Hp = H + 2 * p;       // h's planes: a ring of zeros p wide
  const size_t plane = static_cast<size_t>(Hp * Wp), cells = static_cast<size_t>(H * W), cplane = static_cast<size_t>(H * Wc);
  // keep is 0 on the padding columns, so c and h stay 0 there, as off the map
  std::vector<float> hb0(n * plane, 0.f), hb1(n * plane, 0.f), c(n * cplane, 0.f), keep(cplane, 0.f), fixed(cplane, 0.f);
  float* hb[2] = {hb0.data(), hb1.data()};
  for (int64_t y = 0; y < H; ++y) {
    std::memcpy(&keep[y * Wc], J.keep + m * cells + y * W, W * sizeof(float));
    std::memcpy(&fixed[y * Wc], J.fixed + m * cells + y * W, W * sizeof(float));
    for (int64_t j = 0; j < n; ++j) {
      std::memcpy(hb[0] + j * plane + (y + p) * Wp + p, J.h0 + (m * n + j) * cells + y * W, W * sizeof(float));
      std::memcpy(&c[j * cplane + y * Wc], J.c0 + (m * n + j) * cells + y * W, W * sizeof(float));
    }
  }
  // A tile whose 16 cells are all blocked (keep 0: the map's walls, or its padding) has
  // h = c = 0 after every step: with J.skip it is set so once and then skipped. On the
  // MovingAI game maps 59 % of the tiles are, on the dao maps about 90 %.
  const int64_t nt = Wc / kTile;
  std::vector<char> live(H * nt, !J.skip);
  if (J.skip)
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x = 0; x < Wc; ++x) live[y * nt + x / kTile] |= keep[y * Wc + x] != 0.f;
  if (J.skip && J.k > 0)
    for (int64_t y = 0; y < H; ++y)
      for (int64_t t = 0; t < nt; ++t)
        if (!live[y * nt + t])
          for (int64_t j = 0; j < n; ++j) {
            std::fill_n(hb[0] + j * plane + (y + p) * Wp + p + t * kTile, kTile, 0.f);
            std::fill_n(&c[j * cplane + y * Wc + t * kTile], kTile, 0.f);
          }
  const float* wh = J.w_all;          // [4n, n]: the gates' weights on h
  const float* wt = J.w_all + 4 * n * n;  // [T, n]: the recurrence conv's weights on h per tap
  const v8 one = splat(1.f), m2 = splat(-2.f);
  for (int64_t s = 0; s < J.k; ++s) {
    const float* h = hb[s & 1];
    float* hn = hb[(s + 1) & 1];
    for (int64_t y = 0; y < H; ++y)
      for (int64_t x0 = 0; x0 < Wc; x0 += kTile) {
        if (!live[y * nt + x0 / kTile]) continue;
        // the LSTM's input: the map channels' part of the conv plus sum over taps and channels
        v8 in0 = load(&fixed[y * Wc + x0]), in1 = load(&fixed[y * Wc + x0 + 8]);
        for (int64_t t = 0; t < T; ++t) {
          const int64_t dy = t / F, dx = t % F;
          for (int64_t j = 0; j < n; ++j) {
            const float* hr = h + j * plane + (y + dy) * Wp + x0 + dx;
            const v8 w = splat(wt[t * n + j]);
            in0 += w * load(hr);
            in1 += w * load(hr + 8);
          }
        }
        const float* hc = h + (y + p) * Wp + x0 + p;  // this tile's cells in channel 0
        for (int64_t u = 0; u < n; ++u) {
          v8 a[4][2];  // gates i, f, o, u of unit u on the tile's 16 cells
          for (int q = 0; q < 4; ++q) {
            const v8 bo = splat(J.b[q * n + u]), wx = splat(J.w_x[q * n + u]);
            a[q][0] = bo + wx * in0;
            a[q][1] = bo + wx * in1;
          }
          for (int64_t j = 0; j < n; ++j) {
            const v8 h0v = load(hc + j * plane), h1v = load(hc + j * plane + 8);
            for (int q = 0; q < 4; ++q) {
              const v8 w = splat(wh[(q * n + u) * n + j]);
              a[q][0] += w * h0v;
              a[q][1] += w * h1v;
            }
          }
          float* cr = &c[u * cplane + y * Wc + x0];
          float* hr = hn + u * plane + (y + p) * Wp + x0 + p;
          for (int v = 0; v < 2; ++v) {
            // c' = sig(f) c + sig(i) tanh(u), h' = sig(o) tanh(c'), with sig(z) = 1 / (1 + e^-z)
            // and tanh(z) = (1 - e^-2z) / (1 + e^-2z), over common denominators
            const v8 ei = vexp(-a[0][v]), ef = vexp(-a[1][v]), eo = vexp(-a[2][v]), eu = vexp(m2 * a[3][v]);
            const v8 pi = one + ei, pu = one + eu, pf = one + ef;
            const v8 cn = (load(cr + 8 * v) * pi * pu + (one - eu) * pf) / (pf * pi * pu) * load(&keep[y * Wc + x0 + 8 * v]);
            const v8 ec = vexp(m2 * cn);
            store(cr + 8 * v, cn);
            store(hr + 8 * v, (one - ec) / ((one + eo) * (one + ec)));
          }
        }
      }
  }
  const float* h = hb[J.k & 1];
  for (int64_t j = 0; j < n; ++j)
    for (int64_t y = 0; y < H; ++y) {
      std::memcpy(J.h_out + (m * n + j) * cells + y * W, h + j * plane + (y + p) * Wp + p, W * sizeof(float));
      std::memcpy(J.c_out + (m * n + j) * cells + y * W, &c[j * cplane + y * Wc], W * sizeof(float));
    }
}

#undef PBJAX_AI
