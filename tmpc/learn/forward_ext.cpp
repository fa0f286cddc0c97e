// The deployed forward of tmpc's token transformers (Π^c, Π^w), compiled.
//
// It reads the fused float64 arrays of tmpc/learn/export.py (same names, same
// layouts, row-major, linear maps stored as (in, out)) and computes exactly
// what tmpc.learn.export.NumpyForward computes, for one θ or a batch, without
// allocating per call. Built as the extension module tmpc.learn._forward by
// `pip install -e .` (setup.py); tmpc falls back to the NumPy forward when it
// is not built.
//
// A Forward object holds scratch buffers: one object must not be used from two
// threads at once (the GIL is held throughout, so Python threads are safe).

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;

namespace {

using Vec = std::vector<double>;
constexpr double kLayerNormEps = 1e-5;  // tmpc.learn.export.LAYER_NORM_EPS
constexpr int kHeadRows = 1;
constexpr int kOutputSigmoid = 0;

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define TMPC_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define TMPC_CLONES
#endif

// y[r, :] = b + x[r, :] @ W for r < rows; W is (in, out) row-major.
TMPC_CLONES void affine(const double* __restrict__ x, int rows, int in,
                        const double* __restrict__ W, const double* __restrict__ b, int out,
                        double* __restrict__ y) {
  for (int r = 0; r < rows; ++r) {
    double* __restrict__ yr = y + static_cast<size_t>(r) * out;
    const double* __restrict__ xr = x + static_cast<size_t>(r) * in;
    for (int j = 0; j < out; ++j) yr[j] = b[j];
    int i = 0;
    for (; i + 4 <= in; i += 4) {  // four rows of W per pass over y: a quarter of the y traffic
      const double x0 = xr[i], x1 = xr[i + 1], x2 = xr[i + 2], x3 = xr[i + 3];
      const double* __restrict__ W0 = W + static_cast<size_t>(i) * out;
      const double* __restrict__ W1 = W0 + out;
      const double* __restrict__ W2 = W1 + out;
      const double* __restrict__ W3 = W2 + out;
      for (int j = 0; j < out; ++j) yr[j] += x0 * W0[j] + x1 * W1[j] + x2 * W2[j] + x3 * W3[j];
    }
    for (; i < in; ++i) {
      const double xi = xr[i];
      const double* __restrict__ Wi = W + static_cast<size_t>(i) * out;
      for (int j = 0; j < out; ++j) yr[j] += xi * Wi[j];
    }
  }
}

// x̂ = (x - mean) / sqrt(var + eps) per row of length d.
void normalize(const double* x, int rows, int d, double* y) {
  for (int r = 0; r < rows; ++r) {
    const double* xr = x + static_cast<size_t>(r) * d;
    double* yr = y + static_cast<size_t>(r) * d;
    double mean = 0.0;
    for (int j = 0; j < d; ++j) mean += xr[j];
    mean /= d;
    double var = 0.0;
    for (int j = 0; j < d; ++j) {
      const double c = xr[j] - mean;
      var += c * c;
    }
    const double inv = 1.0 / std::sqrt(var / d + kLayerNormEps);
    for (int j = 0; j < d; ++j) yr[j] = (xr[j] - mean) * inv;
  }
}

// x[i] <- exp(x[i]) for x[i] <= 0 (the only case here: shifted scores and
// -|logit|), branch-free so that it vectorises: x = k ln2 + r with |r| <= ln2/2,
// exp(r) by its Taylor polynomial of degree 13 (error < 1e-16 relative), 2^k
// built in the exponent bits. Arguments below -700 give 0.
TMPC_CLONES void exp_nonpositive(double* __restrict__ x, int n) {
  constexpr double kLog2e = 1.4426950408889634, kLn2Hi = 0.6931471803691238;
  constexpr double kLn2Lo = 1.9082149292705877e-10, kShift = 6755399441055744.0;  // 1.5 * 2^52
  constexpr int64_t kShiftBits = 0x4338000000000000;  // the bits of kShift
  for (int i = 0; i < n; ++i) {
    const double v = x[i] < -700.0 ? -700.0 : x[i];
    const double t = v * kLog2e + kShift;  // 1.5 * 2^52 + round(v log2 e): k in the low bits
    const double kd = t - kShift;
    const double r = (v - kd * kLn2Hi) - kd * kLn2Lo;
    double p = 1.0 / 6227020800.0;  // 1/13!
    p = p * r + 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    int64_t t_bits;
    std::memcpy(&t_bits, &t, sizeof t_bits);
    const int64_t bits = (t_bits - kShiftBits + 1023) << 52;  // 2^k
    double scale;
    std::memcpy(&scale, &bits, sizeof scale);
    x[i] = v <= -700.0 ? 0.0 : p * scale;
  }
}

// Attention of `nq` queries (row stride qs) over T keys/values (row stride kvs)
// for one head of width dh; writes ctx[q, 0:dh] (row stride d). `kt` holds dh * T
// values (the keys, transposed so that the score loops run over T contiguously),
// `scores` nq * T.
TMPC_CLONES void attend(const double* __restrict__ Q, int nq, int qs,
                        const double* __restrict__ K, const double* __restrict__ V, int T,
                        int kvs, int dh, double* __restrict__ kt, double* __restrict__ scores,
                        double* __restrict__ ctx, int d) {
  for (int b = 0; b < T; ++b)
    for (int j = 0; j < dh; ++j) kt[static_cast<size_t>(j) * T + b] = K[static_cast<size_t>(b) * kvs + j];
  for (int a = 0; a < nq; ++a) {
    const double* qa = Q + static_cast<size_t>(a) * qs;
    double* __restrict__ sa = scores + static_cast<size_t>(a) * T;
    for (int b = 0; b < T; ++b) sa[b] = 0.0;
    for (int j = 0; j < dh; ++j) {
      const double q = qa[j];
      const double* __restrict__ kj = kt + static_cast<size_t>(j) * T;
      for (int b = 0; b < T; ++b) sa[b] += q * kj[b];
    }
    double top = sa[0];
    for (int b = 1; b < T; ++b) top = sa[b] > top ? sa[b] : top;
    for (int b = 0; b < T; ++b) sa[b] -= top;
  }
  exp_nonpositive(scores, nq * T);
  for (int a = 0; a < nq; ++a) {
    const double* __restrict__ sa = scores + static_cast<size_t>(a) * T;
    double sum = 0.0;
    for (int b = 0; b < T; ++b) sum += sa[b];
    const double inv = 1.0 / sum;
    double* __restrict__ ca = ctx + static_cast<size_t>(a) * d;
    for (int j = 0; j < dh; ++j) ca[j] = 0.0;
    for (int b = 0; b < T; ++b) {
      const double* __restrict__ vb = V + static_cast<size_t>(b) * kvs;
      const double p = sa[b] * inv;
      for (int j = 0; j < dh; ++j) ca[j] += p * vb[j];
    }
  }
}

// out[i] <- 1 / (1 + exp(-out[i])), evaluated as e/(1+e) or 1/(1+e) with e = exp(-|x|).
void sigmoid(double* out, double* work, int n) {
  for (int i = 0; i < n; ++i) work[i] = -std::fabs(out[i]);
  exp_nonpositive(work, n);
  for (int i = 0; i < n; ++i) {
    const double e = work[i];
    out[i] = out[i] >= 0 ? 1.0 / (1.0 + e) : e / (1.0 + e);
  }
}

Vec take(const py::dict& w, const std::string& name, size_t expected) {
  if (!w.contains(name.c_str())) throw std::invalid_argument("missing array " + name);
  auto a = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(w[name.c_str()]);
  if (!a || static_cast<size_t>(a.size()) != expected)
    throw std::invalid_argument("array " + name + " has the wrong size (expected " +
                                std::to_string(expected) + ")");
  return Vec(a.data(), a.data() + a.size());
}

struct Layer {
  Vec qkv_w, qkv_b, out_w, out_b, ff1_w, ff1_b, ff2_w, ff2_b;
};

class Forward {
 public:
  explicit Forward(const py::dict& w) {
    Vec dims = take(w, "dims", 12);
    D_ = static_cast<int>(dims[0]), T_ = static_cast<int>(dims[1]), L_ = static_cast<int>(dims[2]);
    d_ = static_cast<int>(dims[3]), H_ = static_cast<int>(dims[4]), F_ = static_cast<int>(dims[5]);
    NL_ = static_cast<int>(dims[6]), out_ = static_cast<int>(dims[7]);
    head_ = static_cast<int>(dims[8]), output_ = static_cast<int>(dims[9]);
    skip_ = dims[10] != 0.0, coupling_ = dims[11] != 0.0;
    if (D_ <= 0 || T_ <= 0 || L_ <= 0 || d_ <= 0 || H_ <= 0 || d_ % H_ || F_ <= 0 || out_ <= 0)
      throw std::invalid_argument("inconsistent dims in the deployed weights");
    const size_t d = d_, T = T_, F = F_;
    Vec index = take(w, "token_index", T * L_);
    index_.assign(index.begin(), index.end());
    for (int i : index_)
      if (i < 0 || i > D_) throw std::invalid_argument("token_index out of range");
    embed_w_ = take(w, "embed_weight", T * L_ * d);
    embed_b_ = take(w, "embed_bias", T * d);
    for (int i = 0; i < NL_; ++i) {
      const std::string p = "l" + std::to_string(i) + "_";
      layers_.push_back({take(w, p + "qkv_weight", d * 3 * d), take(w, p + "qkv_bias", 3 * d),
                         take(w, p + "out_weight", d * d), take(w, p + "out_bias", d),
                         take(w, p + "ff1_weight", d * F), take(w, p + "ff1_bias", F),
                         take(w, p + "ff2_weight", F * d), take(w, p + "ff2_bias", d)});
    }
    const size_t m = out_;
    if (head_ == kHeadRows) {
      rq_ = take(w, "rows_query", m * d);
      rkv_w_ = take(w, "rows_kv_weight", d * 2 * d), rkv_b_ = take(w, "rows_kv_bias", 2 * d);
      rbase_ = take(w, "rows_base", m * d);
      rout_w_ = take(w, "rows_out_weight", d * d), rout_b_ = take(w, "rows_out_bias", d);
      rff1_w_ = take(w, "rows_ff1_weight", d * F), rff1_b_ = take(w, "rows_ff1_bias", F);
      rff2_w_ = take(w, "rows_ff2_weight", F), rff2_b_ = take(w, "rows_ff2_bias", 1);
    } else {
      head_w_ = take(w, "head_weight", T * d * m), head_b_ = take(w, "head_bias", m);
    }
    if (skip_) {
      skip_w_ = take(w, "skip_weight", static_cast<size_t>(D_) * m);
      skip_b_ = take(w, "skip_bias", m);
    }
    if (coupling_) {
      lin_w_ = take(w, "linear_weight", static_cast<size_t>(D_) * m);
      lin_b_ = take(w, "linear_bias", m);
      coupling_w_ = take(w, "coupling_weight", m * m);
      zeros_.assign(m, 0.0);
    }
    const size_t rows = head_ == kHeadRows ? (m > T ? m : T) : T;
    x_.resize(rows * d), xn_.resize(rows * d), ctx_.resize(rows * d);
    tmp_.resize(rows * d > m ? rows * d : m);
    qkv_.resize(T * 3 * d), hid_.resize(rows * F), padded_.resize(D_ + 1);
    scores_.resize(rows * T), kt_.resize(T * d), hid2_.resize(m);
  }

  int n_params() const { return D_; }
  int n_outputs() const { return out_; }

  // One θ (D values) -> out (n_out values); false when θ is not finite.
  bool run(const double* theta, double* out) {
    for (int i = 0; i < D_; ++i) {
      if (!std::isfinite(theta[i])) return false;
      padded_[i] = theta[i];
    }
    padded_[D_] = 0.0;
    const int T = T_, d = d_, dh = d_ / H_;
    for (int t = 0; t < T; ++t) {
      double* xt = &x_[static_cast<size_t>(t) * d];
      const double* bt = &embed_b_[static_cast<size_t>(t) * d];
      for (int j = 0; j < d; ++j) xt[j] = bt[j];
      for (int l = 0; l < L_; ++l) {
        const double v = padded_[index_[static_cast<size_t>(t) * L_ + l]];
        const double* wl = &embed_w_[(static_cast<size_t>(t) * L_ + l) * d];
        for (int j = 0; j < d; ++j) xt[j] += v * wl[j];
      }
    }
    for (const Layer& layer : layers_) {
      normalize(x_.data(), T, d, xn_.data());
      affine(xn_.data(), T, d, layer.qkv_w.data(), layer.qkv_b.data(), 3 * d, qkv_.data());
      for (int h = 0; h < H_; ++h)
        attend(&qkv_[h * dh], T, 3 * d, &qkv_[d + h * dh], &qkv_[2 * d + h * dh], T, 3 * d, dh,
               kt_.data(), scores_.data(), &ctx_[h * dh], d);
      affine(ctx_.data(), T, d, layer.out_w.data(), layer.out_b.data(), d, tmp_.data());
      for (size_t i = 0; i < static_cast<size_t>(T) * d; ++i) x_[i] += tmp_[i];
      normalize(x_.data(), T, d, xn_.data());
      affine(xn_.data(), T, d, layer.ff1_w.data(), layer.ff1_b.data(), F_, hid_.data());
      for (size_t i = 0; i < static_cast<size_t>(T) * F_; ++i) hid_[i] = hid_[i] > 0 ? hid_[i] : 0;
      affine(hid_.data(), T, F_, layer.ff2_w.data(), layer.ff2_b.data(), d, tmp_.data());
      for (size_t i = 0; i < static_cast<size_t>(T) * d; ++i) x_[i] += tmp_[i];
    }
    normalize(x_.data(), T, d, xn_.data());
    if (head_ == kHeadRows) {
      rows_head(out);
    } else {
      affine(xn_.data(), 1, T * d, head_w_.data(), head_b_.data(), out_, out);
    }
    if (skip_) {
      affine(padded_.data(), 1, D_, skip_w_.data(), skip_b_.data(), out_, tmp_.data());
      for (int i = 0; i < out_; ++i) out[i] += tmp_[i];
    }
    if (coupling_) {  // out += C relu(linear(θ))
      affine(padded_.data(), 1, D_, lin_w_.data(), lin_b_.data(), out_, hid2_.data());
      for (int i = 0; i < out_; ++i) hid2_[i] = hid2_[i] > 0 ? hid2_[i] : 0.0;
      affine(hid2_.data(), 1, out_, coupling_w_.data(), zeros_.data(), out_, tmp_.data());
      for (int i = 0; i < out_; ++i) out[i] += tmp_[i];
    }
    if (output_ == kOutputSigmoid) sigmoid(out, tmp_.data(), out_);
    return true;
  }

 private:
  void rows_head(double* out) {
    const int T = T_, d = d_, dh = d_ / H_, m = out_;
    affine(xn_.data(), T, d, rkv_w_.data(), rkv_b_.data(), 2 * d, qkv_.data());  // (T, 2d)
    for (int h = 0; h < H_; ++h)
      attend(&rq_[static_cast<size_t>(h) * m * dh], m, dh, &qkv_[h * dh], &qkv_[d + h * dh], T,
             2 * d, dh, kt_.data(), scores_.data(), &ctx_[h * dh], d);
    affine(ctx_.data(), m, d, rout_w_.data(), rout_b_.data(), d, tmp_.data());
    for (size_t i = 0; i < static_cast<size_t>(m) * d; ++i) tmp_[i] += rbase_[i];
    normalize(tmp_.data(), m, d, xn_.data());
    affine(xn_.data(), m, d, rff1_w_.data(), rff1_b_.data(), F_, hid_.data());
    for (int r = 0; r < m; ++r) {
      const double* hr = &hid_[static_cast<size_t>(r) * F_];
      double s = rff2_b_[0];
      for (int j = 0; j < F_; ++j) s += (hr[j] > 0 ? hr[j] : 0.0) * rff2_w_[j];
      out[r] = s;
    }
  }

  int D_, T_, L_, d_, H_, F_, NL_, out_, head_, output_;
  bool skip_ = false, coupling_ = false;
  Vec skip_w_, skip_b_, lin_w_, lin_b_, coupling_w_, zeros_, hid2_;
  std::vector<int> index_;
  Vec embed_w_, embed_b_, head_w_, head_b_;
  Vec rq_, rkv_w_, rkv_b_, rbase_, rout_w_, rout_b_, rff1_w_, rff1_b_, rff2_w_, rff2_b_;
  std::vector<Layer> layers_;
  Vec x_, xn_, ctx_, tmp_, qkv_, hid_, scores_, kt_, padded_;
};

using InArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// (D,) -> (n_out,) array, or None when θ has the wrong shape or is not finite.
py::object predict(Forward& f, const InArray& theta) {
  if (theta.ndim() != 1 || theta.shape(0) != f.n_params()) return py::none();
  py::array_t<double> out(f.n_outputs());
  if (!f.run(theta.data(), out.mutable_data())) return py::none();
  return std::move(out);
}

// (k, D) -> (k, n_out) array, or None as above.
py::object predict_batch(Forward& f, const InArray& theta) {
  if (theta.ndim() != 2 || theta.shape(1) != f.n_params()) return py::none();
  const py::ssize_t k = theta.shape(0);
  py::array_t<double> out({k, static_cast<py::ssize_t>(f.n_outputs())});
  double* o = out.mutable_data();
  for (py::ssize_t r = 0; r < k; ++r)
    if (!f.run(theta.data(r, 0), o + r * f.n_outputs())) return py::none();
  return std::move(out);
}

// Both Π^c and Π^w on one θ: (probabilities, warm start) or None.
py::object predict_pair(Forward& c, Forward& w, const InArray& theta) {
  py::object p = predict(c, theta);
  if (p.is_none()) return p;
  py::object z = predict(w, theta);
  if (z.is_none()) return z;
  return py::make_tuple(p, z);
}

// The C entry other extensions call without Python: tmpc.qp._kernels' range-space step
// runs Π^c through it (tmpc/qp/range_space_ext.cpp declares the same struct). The
// Forward object must outlive the capsule's users (they keep a reference to both).
struct ForwardEntry {
  void* self;
  int (*run)(void*, const double*, double*);
  std::int64_t n_params;
  std::int64_t n_outputs;
};

int run_entry(void* self, const double* theta, double* out) {
  return static_cast<Forward*>(self)->run(theta, out) ? 1 : 0;
}

py::capsule entry(Forward& f) {
  auto* e = new ForwardEntry{&f, &run_entry, f.n_params(), f.n_outputs()};
  return py::capsule(e, "tmpc.forward_entry", [](PyObject* capsule) {
    delete static_cast<ForwardEntry*>(PyCapsule_GetPointer(capsule, "tmpc.forward_entry"));
  });
}

}  // namespace

PYBIND11_MODULE(_forward, m) {
  m.doc() = "Compiled deployed forward of tmpc's token transformers (see tmpc.learn.deploy)";
  py::class_<Forward>(m, "Forward")
      .def(py::init<const py::dict&>(), py::arg("weights"))
      .def_property_readonly("n_params", &Forward::n_params)
      .def_property_readonly("n_outputs", &Forward::n_outputs)
      .def("entry", &entry, "PyCapsule 'tmpc.forward_entry': the C entry other extensions call");
  m.def("predict", &predict, py::arg("forward"), py::arg("theta"));
  m.def("predict_batch", &predict_batch, py::arg("forward"), py::arg("theta"));
  m.def("predict_pair", &predict_pair, py::arg("classifier"), py::arg("warm_start"),
        py::arg("theta"));
}
