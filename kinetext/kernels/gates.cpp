// Fused elementwise steps of the GRU / LSTM recurrences in kinetext/kernels/recurrent.py and decoder.py.
//
// Why by hand: each step's gate arithmetic is ~10-20 separate ATen operations on small slabs, each one a dispatch
// and a pass over memory (docs/benchmarks.md, "Training step"); here it is one pass. No library offers these
// fused steps for CPU training. Optional (KINETEXT_KERNELS=native), built by kinetext/kernels/native.py; the
// Python steps beside it are the fallback (results equal to float32 rounding, tests/test_bptt.py).
//
// Every tensor argument is a 3-D float32 view (S, R, Q) with a unit inner stride; a gated tensor holds its gate
// blocks along dimension `gate_dim` (1: the kernels' (S, gates x C, B) layout; 2: the decoder's (S, B, gates x C)).

#include <ATen/ATen.h>
#include <torch/library.h>

#include <cmath>
#if defined(__AVX512F__)
#include <immintrin.h>
#endif
#include <algorithm>
#include <cstdint>
#include <vector>

namespace {

// exp as plain arithmetic so that the loops vectorise (std::exp is a scalar libm call): Cephes' expf range
// reduction and polynomial, relative error ~2e-7 on [-87, 88]. Always inlined: a loop that calls it out of line
// is not vectorised (gcc left it out of line in one of the GRU forward's two variants, 3.5x slower).
#define KT_INLINE inline __attribute__((always_inline))
KT_INLINE float exp_approx(float x) {
  x = x < -87.0f ? -87.0f : (x > 88.0f ? 88.0f : x);  // (std::fmin does not vectorise)
  const float fx = std::floor(x * 1.44269504088896341f + 0.5f);
  x = x - fx * 0.693359375f + fx * 2.12194440e-4f;
  float y = 1.9875691500e-4f;
  y = y * x + 1.3981999507e-3f;
  y = y * x + 8.3334519073e-3f;
  y = y * x + 4.1665795894e-2f;
  y = y * x + 1.6666665459e-1f;
  y = y * x + 5.0000001201e-1f;
  y = y * x * x + x + 1.0f;
  const int32_t bits = (static_cast<int32_t>(fx) + 127) << 23;
  return y * __builtin_bit_cast(float, bits);
}

KT_INLINE float sigmoid(float x) { return 1.0f / (1.0f + exp_approx(-x)); }
KT_INLINE float tanh_approx(float x) { return 1.0f - 2.0f / (1.0f + exp_approx(2.0f * x)); }

struct View {
  float* data;
  int64_t s0, s1, d0, d1, d2;
  float* row(int64_t i, int64_t j) const { return data + i * s0 + j * s1; }
};

View view(const at::Tensor& t, const char* name) {
  TORCH_CHECK(t.dim() == 3, name, ": expected a 3-D tensor, got ", t.dim(), "-D");
  TORCH_CHECK(t.scalar_type() == at::kFloat, name, ": expected float32");
  TORCH_CHECK(t.stride(2) == 1 || t.size(2) == 1, name, ": the last dimension must be contiguous");
  return {t.data_ptr<float>(), t.stride(0), t.stride(1), t.size(0), t.size(1), t.size(2)};
}

// gate block k (of width c) of a gated tensor, as a View (no tensor made: a narrowed at::Tensor costs ~3 us)
View block(const at::Tensor& t, int64_t gate_dim, int64_t k, int64_t c, const char* name) {
  View v = view(t, name);
  TORCH_CHECK(gate_dim == 1 || gate_dim == 2, "gate_dim must be 1 or 2, got ", gate_dim);
  int64_t& size = gate_dim == 1 ? v.d1 : v.d2;
  TORCH_CHECK(size >= (k + 1) * c, name, ": dimension ", gate_dim, " has ", size, " entries, too few for gate ", k,
              " of width ", c);
  v.data += k * c * (gate_dim == 1 ? v.s1 : 1);
  size = c;
  return v;
}

// Runs fn(row pointers, n, i, j) over every (i, j) row of the views, which must share one shape.
template <size_t N, typename Fn>
void rows(const std::vector<View>& v, Fn fn) {
  for (size_t a = 1; a < N; ++a) {
    TORCH_CHECK(v[a].d0 == v[0].d0 && v[a].d1 == v[0].d1 && v[a].d2 == v[0].d2, "gates: operand ", a,
                " has shape (", v[a].d0, ", ", v[a].d1, ", ", v[a].d2, "), expected (", v[0].d0, ", ", v[0].d1, ", ",
                v[0].d2, ")");
  }
  float* p[N];
  for (int64_t i = 0; i < v[0].d0; ++i) {
    for (int64_t j = 0; j < v[0].d1; ++j) {
      for (size_t a = 0; a < N; ++a) p[a] = v[a].row(i, j);
      fn(p, v[0].d2, i, j);
    }
  }
}

// A per-gate vector (S, gates x C), a bias or a bias gradient: for row (i, j) of gate block k it is one value
// (gate_dim 1: rows are features) or a row of values (gate_dim 2: rows are batch entries).
struct PerGate {
  float* data = nullptr;
  int64_t s0 = 0, c = 0, gate_dim = 1;
  float* row(int64_t block, int64_t i, int64_t j) const { return data + i * s0 + block * c + (gate_dim == 1 ? j : 0); }
  // bias gradients summed while a step's gate gradients are in cache: += the row's sum over the batch
  void add(int64_t block, const float* row_in, int64_t q, int64_t i, int64_t j) const {
    float* a = row(block, i, j);
    if (gate_dim == 1) {
      float sum = 0.0f;
      for (int64_t e = 0; e < q; ++e) sum += row_in[e];
      a[0] += sum;
    } else {
#pragma GCC ivdep
      for (int64_t e = 0; e < q; ++e) a[e] += row_in[e];
    }
  }
};

PerGate per_gate(const at::Tensor& t, int64_t gates, int64_t c, int64_t gate_dim, const char* name) {
  TORCH_CHECK(t.dim() == 2 && t.scalar_type() == at::kFloat && t.stride(1) == 1 && t.size(1) == gates * c, name,
              ": expected a float32 (S, ", gates * c, ") bias or bias gradient with a contiguous last dimension");
  return {t.data_ptr<float>(), t.stride(0), c, gate_dim};
}

PerGate optional_per_gate(const c10::optional<at::Tensor>& t, int64_t gates, int64_t c, int64_t gate_dim,
                          const char* name) {
  return t.has_value() && t->defined() ? per_gate(*t, gates, c, gate_dim, name) : PerGate{};
}

template <bool Vec>
void gru_forward_row(float** p, const float* const* b, int64_t q) {
  const float *ir = p[0], *iz = p[1], *in = p[2], *hr = p[3], *hz = p[4], *hn = p[5], *hp = p[6];
  float *r_o = p[7], *z_o = p[8], *n_o = p[9], *ghn_o = p[10], *h_o = p[11];
  const float *b_ir = b[0], *b_iz = b[1], *b_in = b[2], *b_hr = b[3], *b_hz = b[4], *b_hn = b[5];
  // gate_dim 1: one bias value per row
  const float c_r = b_ir[0] + b_hr[0], c_z = b_iz[0] + b_hz[0], c_in = b_in[0], c_hn = b_hn[0];
#pragma GCC ivdep
  for (int64_t e = 0; e < q; ++e) {
    const float r = sigmoid(ir[e] + hr[e] + (Vec ? b_ir[e] + b_hr[e] : c_r));
    const float z = sigmoid(iz[e] + hz[e] + (Vec ? b_iz[e] + b_hz[e] : c_z));
    const float ghn_e = hn[e] + (Vec ? b_hn[e] : c_hn);
    const float nn = tanh_approx(in[e] + (Vec ? b_in[e] : c_in) + r * ghn_e);
    r_o[e] = r;
    z_o[e] = z;
    n_o[e] = nn;
    ghn_o[e] = ghn_e;
    h_o[e] = nn + z * (hp[e] - nn);
  }
}

// GRU forward step: gi, gh (gated r | z | n, the input- and hidden-side products), their biases b_ih, b_hh, h ->
// r, z into rz, n, the hidden-side n pre-activation (W_hn h + b_hn) kept in ghn, and h_new = (1 - z) n + z h.
// (Adding the biases here saves the products' bias-broadcast copies: 3.9 ms per encoder call.)
void gru_forward(const at::Tensor& gi, const at::Tensor& gh, const at::Tensor& b_ih, const at::Tensor& b_hh,
                 const at::Tensor& h, const at::Tensor& rz, const at::Tensor& n, const at::Tensor& ghn,
                 const at::Tensor& h_new, int64_t gate_dim) {
  const int64_t c = h.size(gate_dim);
  std::vector<View> v = {block(gi, gate_dim, 0, c, "gi"), block(gi, gate_dim, 1, c, "gi"),
                         block(gi, gate_dim, 2, c, "gi"), block(gh, gate_dim, 0, c, "gh"),
                         block(gh, gate_dim, 1, c, "gh"), block(gh, gate_dim, 2, c, "gh"),
                         view(h, "h"), block(rz, gate_dim, 0, c, "rz"), block(rz, gate_dim, 1, c, "rz"),
                         view(n, "n"), view(ghn, "ghn"), view(h_new, "h_new")};
  const PerGate bi = per_gate(b_ih, 3, c, gate_dim, "b_ih"), bh = per_gate(b_hh, 3, c, gate_dim, "b_hh");
  TORCH_CHECK(b_ih.size(0) == v[0].d0 && b_hh.size(0) == v[0].d0, "b_ih, b_hh: expected ", v[0].d0, " rows");
  rows<12>(v, [&bi, &bh, gate_dim](float** p, int64_t q, int64_t i, int64_t j) {
    const float* b[6] = {bi.row(0, i, j), bi.row(1, i, j), bi.row(2, i, j),
                         bh.row(0, i, j), bh.row(1, i, j), bh.row(2, i, j)};
    if (gate_dim == 1) {
      gru_forward_row<false>(p, b, q);
    } else {
      gru_forward_row<true>(p, b, q);
    }
  });
}

// GRU backward step: dh = dh_a + dh_b (dh_b may be empty) and the step's r, z (rz), n, ghn, h -> the gate
// gradients d_gh = [d_r | d_z | d_an r] (hidden side), d_an (input side's n block) and dhz = dh z, the part of
// the previous state's gradient that bypasses the product with W_hh; with sum_gh / sum_an, their bias gradients
// accumulated.
void gru_backward(const at::Tensor& dh_a, const c10::optional<at::Tensor>& dh_b, const at::Tensor& rz,
                  const at::Tensor& n, const at::Tensor& ghn, const at::Tensor& h, const at::Tensor& d_gh,
                  const at::Tensor& d_an, const at::Tensor& dhz, int64_t gate_dim,
                  const c10::optional<at::Tensor>& sum_gh, const c10::optional<at::Tensor>& sum_an) {
  const int64_t c = h.size(gate_dim);
  const PerGate acc_gh = optional_per_gate(sum_gh, 3, c, gate_dim, "sum_gh");
  const PerGate acc_an = optional_per_gate(sum_an, 1, c, gate_dim, "sum_an");
  TORCH_CHECK((acc_gh.data == nullptr) == (acc_an.data == nullptr), "sum_gh and sum_an go together");
  const bool two = dh_b.has_value() && dh_b->defined();
  std::vector<View> v = {view(dh_a, "dh"), view(two ? *dh_b : dh_a, "dh_b"), block(rz, gate_dim, 0, c, "rz"),
                         block(rz, gate_dim, 1, c, "rz"), view(n, "n"), view(ghn, "ghn"), view(h, "h"),
                         block(d_gh, gate_dim, 0, c, "d_gh"), block(d_gh, gate_dim, 1, c, "d_gh"),
                         block(d_gh, gate_dim, 2, c, "d_gh"), view(d_an, "d_an"), view(dhz, "dhz")};
  const float both = two ? 1.0f : 0.0f;
  rows<12>(v, [both, &acc_gh, &acc_an](float** p, int64_t q, int64_t row_i, int64_t row_j) {
    const float *da = p[0], *db = p[1], *rp = p[2], *zp = p[3], *np = p[4], *gp = p[5], *hp = p[6];
    float *d_r = p[7], *d_z = p[8], *d_ghn = p[9], *d_n = p[10], *d_hz = p[11];
#pragma GCC ivdep
    for (int64_t e = 0; e < q; ++e) {
      const float dh = da[e] + both * db[e];
      const float r = rp[e], z = zp[e], nn = np[e];
      const float an = dh * (1.0f - z) * (1.0f - nn * nn);
      d_r[e] = an * gp[e] * r * (1.0f - r);
      d_z[e] = dh * (hp[e] - nn) * z * (1.0f - z);
      d_ghn[e] = an * r;
      d_n[e] = an;
      d_hz[e] = dh * z;
    }
    if (acc_gh.data != nullptr) {
      for (int64_t k = 0; k < 3; ++k) acc_gh.add(k, p[7 + k], q, row_i, row_j);
      acc_an.add(0, d_n, q, row_i, row_j);
    }
  });
}

// LSTM forward step: gi + gh = gate pre-activations (i | f | g | o; input and hidden side, biases included) ->
// the activated gates into a, c_new = f c + i g, h_new = o tanh(c_new).
void lstm_forward(const at::Tensor& gi, const at::Tensor& gh, const at::Tensor& c_prev, const at::Tensor& a,
                  const at::Tensor& c_new, const at::Tensor& h_new, int64_t gate_dim) {
  const int64_t c = c_prev.size(gate_dim);
  std::vector<View> v = {block(gi, gate_dim, 0, c, "gi"), block(gi, gate_dim, 1, c, "gi"),
                         block(gi, gate_dim, 2, c, "gi"), block(gi, gate_dim, 3, c, "gi"),
                         block(gh, gate_dim, 0, c, "gh"), block(gh, gate_dim, 1, c, "gh"),
                         block(gh, gate_dim, 2, c, "gh"), block(gh, gate_dim, 3, c, "gh"),
                         block(a, gate_dim, 0, c, "a"),   block(a, gate_dim, 1, c, "a"),
                         block(a, gate_dim, 2, c, "a"),   block(a, gate_dim, 3, c, "a"),
                         view(c_prev, "c"),                     view(c_new, "c_new"),
                         view(h_new, "h_new")};
  rows<15>(v, [](float** p, int64_t q, int64_t, int64_t) {
    const float *xi = p[0], *xf = p[1], *xg = p[2], *xo = p[3], *hi = p[4], *hf = p[5], *hg = p[6], *ho = p[7];
    float *ai = p[8], *af = p[9], *ag = p[10], *ao = p[11];
    const float* cp = p[12];
    float *c_o = p[13], *h_o = p[14];
#pragma GCC ivdep
    for (int64_t e = 0; e < q; ++e) {
      const float i = sigmoid(xi[e] + hi[e]), f = sigmoid(xf[e] + hf[e]);
      const float g = tanh_approx(xg[e] + hg[e]), o = sigmoid(xo[e] + ho[e]);
      const float cn = f * cp[e] + i * g;
      ai[e] = i;
      af[e] = f;
      ag[e] = g;
      ao[e] = o;
      c_o[e] = cn;
      h_o[e] = o * tanh_approx(cn);
    }
  });
}

// LSTM backward step: dh = dh_a + dh_b, dc (in: from the next step; out: to the previous one), the activated
// gates a, c_prev, c -> d_a, the gate pre-activation gradients (their sums over the batch added to sum_a).
void lstm_backward(const at::Tensor& dh_a, const at::Tensor& dh_b, const at::Tensor& dc, const at::Tensor& a,
                   const at::Tensor& c_prev, const at::Tensor& c_cur, const at::Tensor& d_a, int64_t gate_dim,
                   const c10::optional<at::Tensor>& sum_a) {
  const int64_t c = c_prev.size(gate_dim);
  const PerGate acc = optional_per_gate(sum_a, 4, c, gate_dim, "sum_a");
  std::vector<View> v = {view(dh_a, "dh"), view(dh_b, "dh_b"), view(dc, "dc"), block(a, gate_dim, 0, c, "a"),
                         block(a, gate_dim, 1, c, "a"), block(a, gate_dim, 2, c, "a"),
                         block(a, gate_dim, 3, c, "a"), view(c_prev, "c"), view(c_cur, "c_cur"),
                         block(d_a, gate_dim, 0, c, "d_a"), block(d_a, gate_dim, 1, c, "d_a"),
                         block(d_a, gate_dim, 2, c, "d_a"), block(d_a, gate_dim, 3, c, "d_a")};
  rows<13>(v, [&acc](float** p, int64_t q, int64_t row_i, int64_t row_j) {
    const float *da = p[0], *db = p[1], *ip = p[3], *fp = p[4], *gp = p[5], *op = p[6], *cp = p[7], *cc = p[8];
    float *dcp = p[2], *d_i = p[9], *d_f = p[10], *d_g = p[11], *d_o = p[12];
#pragma GCC ivdep
    for (int64_t e = 0; e < q; ++e) {
      const float dh = da[e] + db[e];
      const float i = ip[e], f = fp[e], g = gp[e], o = op[e];
      const float tc = tanh_approx(cc[e]);
      const float dcell = dcp[e] + dh * o * (1.0f - tc * tc);
      d_i[e] = dcell * g * i * (1.0f - i);
      d_f[e] = dcell * cp[e] * f * (1.0f - f);
      d_g[e] = dcell * i * (1.0f - g * g);
      d_o[e] = dh * tc * o * (1.0f - o);
      dcp[e] = dcell * f;
    }
    if (acc.data != nullptr) {
      for (int64_t k = 0; k < 4; ++k) acc.add(k, p[9 + k], q, row_i, row_j);
    }
  });
}

// dst[s] = src[s]^T for contiguous (S, O, I) -> (S, I, O). ATen's transposed copy took 8 ms for a 4096 x 1024
// matrix here, a plain copy 1.8 ms; 32 x 32 scalar tiles 3.5 ms. With AVX-512, 16 x 16 blocks transposed in
// registers, in 32 x 128 tiles, and for a large aligned dst non-temporal stores: inside a training step the caches
// hold dirty lines, and with plain stores the same transpose took 7-9 ms against 2.5 ms (a plain copy: 2.9). Without
// AVX-512 (and at the edges), the scalar tiles.
#if defined(__AVX512F__)
inline __m512 lanes(__m512 a, __m512 b, int imm_even) {  // lanes (0, 2) or (1, 3) of a, then the same of b
  return imm_even ? _mm512_shuffle_f32x4(a, b, 0x88) : _mm512_shuffle_f32x4(a, b, 0xdd);
}

template <bool Stream>
inline void transpose16(const float* a, int64_t lda, float* b, int64_t ldb) {
  __m512 r[16], u[16];
  for (int i = 0; i < 16; ++i) r[i] = _mm512_loadu_ps(a + i * lda);
  for (int i = 0; i < 16; i += 2) {  // per 128-bit lane: rows i, i + 1 interleaved by element
    u[i] = _mm512_unpacklo_ps(r[i], r[i + 1]);
    u[i + 1] = _mm512_unpackhi_ps(r[i], r[i + 1]);
  }
  for (int g = 0; g < 16; g += 4) {  // u[g + m], lane L: column 4 L + m of rows g .. g + 3
    const __m512d t0 = _mm512_castps_pd(u[g]), t1 = _mm512_castps_pd(u[g + 1]);
    const __m512d t2 = _mm512_castps_pd(u[g + 2]), t3 = _mm512_castps_pd(u[g + 3]);
    r[g] = _mm512_castpd_ps(_mm512_unpacklo_pd(t0, t2));
    r[g + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(t0, t2));
    r[g + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(t1, t3));
    r[g + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(t1, t3));
  }
  const auto store = [](float* at, __m512 x) { Stream ? _mm512_stream_ps(at, x) : _mm512_storeu_ps(at, x); };
  for (int m = 0; m < 4; ++m) {  // output row 4 L + m = lane L of r[m], r[4 + m], r[8 + m], r[12 + m]
    const __m512 v0 = lanes(r[m], r[4 + m], 1), v1 = lanes(r[m], r[4 + m], 0);
    const __m512 w0 = lanes(r[8 + m], r[12 + m], 1), w1 = lanes(r[8 + m], r[12 + m], 0);
    store(b + m * ldb, lanes(v0, w0, 1));
    store(b + (4 + m) * ldb, lanes(v1, w1, 1));
    store(b + (8 + m) * ldb, lanes(v0, w0, 0));
    store(b + (12 + m) * ldb, lanes(v1, w1, 0));
  }
}

template <bool Stream>
void transpose_blocks(const float* a, float* b, int64_t o, int64_t in, int64_t r_end, int64_t c_end) {
  for (int64_t rt = 0; rt < r_end; rt += 32) {
    for (int64_t ct = 0; ct < c_end; ct += 128) {
      for (int64_t r0 = rt; r0 < std::min(rt + 32, r_end); r0 += 16) {
        for (int64_t c0 = ct; c0 < std::min(ct + 128, c_end); c0 += 16) {
          transpose16<Stream>(a + r0 * in + c0, in, b + c0 * o + r0, o);
        }
      }
    }
  }
}
#endif

// b[c][r] = a[r][c] for r in [r0, r1), c in [c0, c1): a is (., in), b is (., o)
inline void transpose_scalar(const float* a, float* b, int64_t in, int64_t o, int64_t r0, int64_t r1, int64_t c0,
                             int64_t c1) {
  for (int64_t cc = c0; cc < c1; ++cc) {
    float* out = b + cc * o;
    for (int64_t r = r0; r < r1; ++r) out[r] = a[r * in + cc];
  }
}

void transpose_into(const at::Tensor& src, const at::Tensor& dst) {
  TORCH_CHECK(src.dim() == 3 && src.is_contiguous() && dst.is_contiguous() && src.scalar_type() == at::kFloat &&
                  dst.scalar_type() == at::kFloat && dst.size(0) == src.size(0) && dst.size(1) == src.size(2) &&
                  dst.size(2) == src.size(1),
              "transpose_into: expected contiguous float32 (S, O, I) and (S, I, O)");
  constexpr int64_t tile = 32;
  const int64_t n_s = src.size(0), o = src.size(1), in = src.size(2);
  const float* a = src.data_ptr<float>();
  float* b = dst.data_ptr<float>();
#if defined(__AVX512F__)
  // streaming stores need 64-byte aligned dst rows; below 1 MiB a matrix is better left in cache
  const bool stream = o % 16 == 0 && reinterpret_cast<uintptr_t>(b) % 64 == 0 && o * in * 4 >= (1 << 20);
#endif
  for (int64_t s = 0; s < n_s; ++s, a += o * in, b += o * in) {
    int64_t r_done = 0;
#if defined(__AVX512F__)
    const int64_t c_done = in - in % 16;
    r_done = o - o % 16;
    if (stream) {
      transpose_blocks<true>(a, b, o, in, r_done, c_done);
    } else {
      transpose_blocks<false>(a, b, o, in, r_done, c_done);
    }
    transpose_scalar(a, b, in, o, 0, r_done, c_done, in);  // the columns right of the blocks
#endif
    for (int64_t r0 = r_done; r0 < o; r0 += tile) {  // the rows below them (every row without AVX-512)
      const int64_t r1 = std::min(r0 + tile, o);
      for (int64_t c0 = 0; c0 < in; c0 += tile) transpose_scalar(a, b, in, o, r0, r1, c0, std::min(c0 + tile, in));
    }
  }
#if defined(__AVX512F__)
  if (stream) _mm_sfence();  // the streamed lines are visible before anything reads dst
#endif
}

}  // namespace

TORCH_LIBRARY(kinetext_gates, m) {
  m.def("gru_forward(Tensor gi, Tensor gh, Tensor b_ih, Tensor b_hh, Tensor h, Tensor(a!) rz, Tensor(b!) n, "
        "Tensor(c!) ghn, Tensor(d!) h_new, int gate_dim) -> ()");
  m.def("gru_backward(Tensor dh_a, Tensor? dh_b, Tensor rz, Tensor n, Tensor ghn, Tensor h, Tensor(a!) d_gh, "
        "Tensor(b!) d_an, Tensor(c!) dhz, int gate_dim, Tensor(d!)? sum_gh=None, Tensor(e!)? sum_an=None) -> ()");
  m.def("lstm_forward(Tensor gi, Tensor gh, Tensor c_prev, Tensor(a!) a, Tensor(b!) c_new, Tensor(c!) h_new, "
        "int gate_dim) -> ()");
  m.def("lstm_backward(Tensor dh_a, Tensor dh_b, Tensor(a!) dc, Tensor a, Tensor c_prev, Tensor c, "
        "Tensor(b!) d_a, int gate_dim, Tensor(c!)? sum_a=None) -> ()");
  m.def("transpose_into(Tensor src, Tensor(a!) dst) -> ()");
}

TORCH_LIBRARY_IMPL(kinetext_gates, CPU, m) {
  m.impl("gru_forward", &gru_forward);
  m.impl("gru_backward", &gru_backward);
  m.impl("lstm_forward", &lstm_forward);
  m.impl("lstm_backward", &lstm_backward);
  m.impl("transpose_into", &transpose_into);
}
