// The range-space kernel: the exact optimum of a parametric QP on any working set,
// certified, with up to `max_rounds` repair rounds (the math is in tmpc/qp/range_space.py;
// tmpc/qp/range_space_ref.py is the NumPy reference the tests compare this with).
//
// Compiled into tmpc.qp._kernels (kernels_ext.cpp calls register_range_space). One
// RangeSpace object owns every buffer it writes: no allocation per call. The GIL is
// held throughout, so one object must not be shared between threads of another runtime.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include "dual_active_set.hpp"

namespace py = pybind11;
using tmpc_active_set::kInfeasible;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Mask = py::array_t<bool, py::array::c_style | py::array::forcecast>;
using Shift = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;
using Vec = std::vector<double>;

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
#define TMPC_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define TMPC_CLONES
#endif

constexpr int kPrevious = 0, kPredicted = 1, kActiveSet = 3;
constexpr int kStepNumerical = -1, kStepInfeasible = -2;  // step()'s codes without an answer
constexpr int kDependent = -1, kUncertified = -2, kTooMany = -3, kStuck = -4;

// What tmpc.learn._forward exports in its "tmpc.forward_entry" capsule (Forward.entry()).
struct ForwardEntry {
    void* self;
    int (*run)(void*, const double*, double*);
    std::int64_t n_params;
    std::int64_t n_outputs;
};

TMPC_CLONES double dot(const double* __restrict__ a, const double* __restrict__ b, int size) {
    double sum = 0.0;
#pragma omp simd reduction(+ : sum)
    for (int j = 0; j < size; ++j) sum += a[j] * b[j];
    return sum;
}

TMPC_CLONES void axpy(double a, const double* __restrict__ x, double* __restrict__ y, int size) {
#pragma omp simd
    for (int j = 0; j < size; ++j) y[j] += a * x[j];
}

// y += A x for A stored by columns (rows x cols, column-major), four columns per pass
// over y: a quarter of the loads and stores of y that one axpy per column costs.
TMPC_CLONES void gemv_columns(const double* __restrict__ A, const double* __restrict__ x,
                              double* __restrict__ y, int rows, int cols) {
    int j = 0;
    for (; j + 4 <= cols; j += 4) {
        const double x0 = x[j], x1 = x[j + 1], x2 = x[j + 2], x3 = x[j + 3];
        const double* __restrict__ A0 = A + static_cast<size_t>(j) * rows;
        const double* __restrict__ A1 = A0 + rows;
        const double* __restrict__ A2 = A1 + rows;
        const double* __restrict__ A3 = A2 + rows;
#pragma omp simd
        for (int i = 0; i < rows; ++i) y[i] += x0 * A0[i] + x1 * A1[i] + x2 * A2[i] + x3 * A3[i];
    }
    for (; j < cols; ++j) {
        const double xj = x[j];
        const double* __restrict__ Aj = A + static_cast<size_t>(j) * rows;
#pragma omp simd
        for (int i = 0; i < rows; ++i) y[i] += xj * Aj[i];
    }
}

// slack = h - Gx, with max(0, -slack), max |Gx| and max |h| (vectorised max reductions;
// a NaN cannot hide in them: prepare() rejects non-finite h, and a NaN z makes the gap NaN).
TMPC_CLONES void slack_norms(const double* __restrict__ h, const double* __restrict__ Gx,
                             double* __restrict__ slack, int m, double& primal, double& Gx_inf,
                             double& h_inf) {
    double p = 0.0, g = 0.0, b = 0.0;
#pragma omp simd reduction(max : p, g, b)
    for (int i = 0; i < m; ++i) {
        const double s = h[i] - Gx[i];
        slack[i] = s;
        p = -s > p ? -s : p;
        g = std::fabs(Gx[i]) > g ? std::fabs(Gx[i]) : g;
        b = std::fabs(h[i]) > b ? std::fabs(h[i]) : b;
    }
    primal = p, Gx_inf = g, h_inf = b;
}

// out = (zᵀPz, qᵀz, |Pz + q + Gᵀy|, |Pz|, |q|, |Gᵀy|), max norms, in one pass.
TMPC_CLONES void stationarity_norms(const double* __restrict__ z, const double* __restrict__ Px,
                                    const double* __restrict__ q, const double* __restrict__ Gty,
                                    int n, double* out) {
    double xPx = 0.0, qx = 0.0, r = 0.0, a = 0.0, b = 0.0, c = 0.0;
#pragma omp simd reduction(+ : xPx, qx) reduction(max : r, a, b, c)
    for (int j = 0; j < n; ++j) {
        xPx += z[j] * Px[j];
        qx += q[j] * z[j];
        const double g = std::fabs(Px[j] + q[j] + Gty[j]);
        r = g > r ? g : r;
        a = std::fabs(Px[j]) > a ? std::fabs(Px[j]) : a;
        b = std::fabs(q[j]) > b ? std::fabs(q[j]) : b;
        c = std::fabs(Gty[j]) > c ? std::fabs(Gty[j]) : c;
    }
    out[0] = xPx, out[1] = qx, out[2] = r, out[3] = a, out[4] = b, out[5] = c;
}

// 0 when every entry is finite, NaN otherwise (x * 0 is NaN exactly for inf and NaN).
TMPC_CLONES double non_finite(const double* __restrict__ v, int size) {
    double sum = 0.0;
#pragma omp simd reduction(+ : sum)
    for (int i = 0; i < size; ++i) sum += v[i] * 0.0;
    return sum;
}

// A fixed (rows x cols) matrix for y = c + A x, kept by columns: dense, or sparse when
// it has few non-zeros (then only those are visited).
class ColumnMap {
  public:
    void assign(const double* rowmajor, int rows, int cols, double max_density) {
        rows_ = rows;
        cols_ = cols;
        std::int64_t nonzeros = 0;
        for (std::int64_t i = 0; i < static_cast<std::int64_t>(rows) * cols; ++i)
            nonzeros += rowmajor[i] != 0.0;
        sparse_ = nonzeros <= max_density * static_cast<double>(rows) * cols;
        start_.assign(1, 0);
        for (int j = 0; j < cols; ++j) {
            for (int i = 0; i < rows; ++i) {
                const double a = rowmajor[static_cast<size_t>(i) * cols + j];
                if (!sparse_) {
                    dense_.push_back(a);
                } else if (a != 0.0) {
                    index_.push_back(i);
                    value_.push_back(a);
                }
            }
            start_.push_back(static_cast<int>(index_.size()));
        }
    }

    // y = offset + A x (y = A x without an offset)
    void apply(const double* offset, const double* x, double* y) const {
        if (offset != nullptr)
            std::memcpy(y, offset, sizeof(double) * rows_);
        else
            std::fill(y, y + rows_, 0.0);
        if (!sparse_) {
            gemv_columns(dense_.data(), x, y, rows_, cols_);
            return;
        }
        for (int j = 0; j < cols_; ++j) {
            const double xj = x[j];
            for (int p = start_[j]; p < start_[j + 1]; ++p) y[index_[p]] += value_[p] * xj;
        }
    }

  private:
    int rows_ = 0, cols_ = 0;
    bool sparse_ = false;
    Vec dense_, value_;
    std::vector<int> start_, index_;
};

Vec copy_of(const py::dict& arrays, const char* name, py::ssize_t size) {
    Array a = arrays[name].cast<Array>();
    if (a.size() != size)
        throw py::value_error(std::string(name) + " has " + std::to_string(a.size()) +
                              " entries, expected " + std::to_string(size));
    return Vec(a.data(), a.data() + size);
}

}  // namespace

class RangeSpace {
  public:
    RangeSpace(const py::dict& arrays, const py::tuple& tolerances, double pivot_tolerance,
               int max_rounds, double max_density)
        : pivot_(pivot_tolerance), max_rounds_(max_rounds) {
        Array P = arrays["P"].cast<Array>(), qmap = arrays["q_theta"].cast<Array>();
        Array G = arrays["G"].cast<Array>();
        if (P.ndim() != 2 || G.ndim() != 2 || qmap.ndim() != 2)
            throw py::value_error("P, G and q_theta must be matrices");
        n_ = static_cast<int>(P.shape(0));
        m_ = static_cast<int>(G.shape(0));
        d_ = static_cast<int>(qmap.shape(1));
        const py::ssize_t n = n_, m = m_, d = d_;
        P_ = copy_of(arrays, "P", n * n);
        G_ = copy_of(arrays, "G", m * n);
        gain_ = copy_of(arrays, "gain", m * n);
        S_ = copy_of(arrays, "S", m * m);
        q0_ = copy_of(arrays, "q0", n);
        h0_ = copy_of(arrays, "h0", m);
        z0_ = copy_of(arrays, "z0", n);
        qmap_.assign(copy_of(arrays, "q_theta", n * d).data(), n_, d_, max_density);
        hmap_.assign(copy_of(arrays, "h_theta", m * d).data(), m_, d_, max_density);
        zmap_.assign(copy_of(arrays, "z_theta", n * d).data(), n_, d_, max_density);
        Gmap_.assign(G_.data(), m_, n_, max_density);
        Shift shift = arrays["shift"].cast<Shift>();
        if (shift.size() != m) throw py::value_error("shift must have one entry per row");
        for (py::ssize_t i = 0; i < m; ++i) {
            const std::int64_t s = shift.data()[i];
            if (s < 0 || s >= m) throw py::value_error("shift holds a row index out of range");
            shift_.push_back(static_cast<int>(s));
        }
        if (tolerances.size() != 4)
            throw py::value_error("tolerances must be (primal, dual, gap, relative)");
        tol_primal_ = tolerances[0].cast<double>();
        tol_dual_ = tolerances[1].cast<double>();
        tol_gap_ = tolerances[2].cast<double>();
        tol_relative_ = tolerances[3].cast<double>();
        // s_u(θ) = h(θ) - G z_u(θ) = (h0 - G z0) + (H - G Z) θ, for the active-set method
        {
            Vec hmap = copy_of(arrays, "h_theta", m * d), zmap = copy_of(arrays, "z_theta", n * d);
            Vec smap(static_cast<size_t>(m) * d);
            s0_.assign(m, 0.0);
            for (int i = 0; i < m_; ++i) {
                const double* Gi = G_.data() + static_cast<size_t>(i) * n_;
                s0_[i] = h0_[i] - dot(Gi, z0_.data(), n_);
                for (int j = 0; j < d_; ++j) {
                    double sum = hmap[static_cast<size_t>(i) * d_ + j];
                    for (int c = 0; c < n_; ++c) sum -= Gi[c] * zmap[static_cast<size_t>(c) * d_ + j];
                    smap[static_cast<size_t>(i) * d_ + j] = sum;
                }
            }
            smap_.assign(smap.data(), m_, d_, max_density);
        }
        su_.assign(m, 0.0), ray_.assign(m, 0.0);
        dual_.init(S_.data(), m_, n_, pivot_);
        max_iterations_ = 4 * (m_ + n_) + 100;
        zu_.assign(n, 0.0), q_.assign(n, 0.0), z_.assign(n, 0.0), Px_.assign(n, 0.0);
        Gty_.assign(n, 0.0), lam_.assign(n, 0.0);
        h_.assign(m, 0.0), Gx_.assign(m, 0.0), y_.assign(m, 0.0), slack_.assign(m, 0.0);
        probs_.assign(m, 0.0);
        chol_.assign(n * n, 0.0);
        index_.assign(n, 0);
        working_.assign(m, 0), active_.assign(m, 0);
        values_.assign(14, 0.0);
    }

    int solve_mask(const Array& theta, const Mask& mask, int candidate) {
        prepare(theta);
        check_rows("working set", mask.size(), mask.ndim());
        for (int i = 0; i < m_; ++i) working_[i] = mask.data()[i];
        return attempt(candidate);
    }

    int solve_probabilities(const Array& theta, const Array& p, double threshold, int candidate) {
        prepare(theta);
        check_rows("probabilities", p.size(), p.ndim());
        for (int i = 0; i < m_; ++i) working_[i] = p.data()[i] >= threshold;
        return attempt(candidate);
    }

    // The dual active-set method from the rows `mask`: the iterations, or a failure code
    // (kInfeasible: the ray view holds the Farkas ray).
    int solve_complete(const Array& theta, const Mask& mask, int candidate) {
        prepare(theta);
        check_rows("working set", mask.size(), mask.ndim());
        for (int i = 0; i < m_; ++i) working_[i] = mask.data()[i];
        return complete(candidate);
    }

    // The previous accepted set shifted, then the forward's prediction, each solved and
    // certified as it is; then (with `complete`) the dual active-set method from the
    // prediction (or the shifted previous set, or none): the candidate, kStepInfeasible or
    // kStepNumerical (without `complete`: -1 when neither candidate was right).
    int step(const Array& theta, bool use_previous, double threshold, bool complete_it) {
        prepare(theta);
        const bool previous = use_previous && has_previous_;
        if (previous) {
            for (int i = 0; i < m_; ++i) working_[i] = active_[shift_[i]];
            if (attempt(kPrevious, 0) >= 0) return kPrevious;
        }
        if (forward_ != nullptr) {
            if (!forward_->run(forward_->self, theta.data(), probs_.data()))
                throw py::value_error("the deployed forward rejected θ");
            for (int i = 0; i < m_; ++i) working_[i] = probs_[i] >= threshold;
            if (attempt(kPredicted, 0) >= 0) return kPredicted;
        } else if (!previous) {
            std::fill(working_.begin(), working_.end(), 0);
        }  // else working_ still holds the shifted previous set
        if (!complete_it) return kStepNumerical;
        const int code = complete(kActiveSet);
        if (code >= 0) return candidate_;
        return code == kInfeasible ? kStepInfeasible : kStepNumerical;
    }

    void set_forward(py::object forward) {
        if (forward.is_none()) {
            forward_ = nullptr;
            forward_owner_ = py::none();
            return;
        }
        py::object capsule = forward.attr("entry")();
        auto* entry = static_cast<ForwardEntry*>(
            PyCapsule_GetPointer(capsule.ptr(), "tmpc.forward_entry"));
        if (entry == nullptr) throw py::error_already_set();
        if (entry->n_params != d_ || entry->n_outputs != m_)
            throw py::value_error("the forward maps " + std::to_string(entry->n_params) + " -> " +
                                  std::to_string(entry->n_outputs) + ", the QP needs " +
                                  std::to_string(d_) + " -> " + std::to_string(m_));
        forward_owner_ = py::make_tuple(forward, capsule);  // keeps both alive
        forward_ = entry;
    }

    void reset() { has_previous_ = false; }

    int n_, m_, d_;
    Vec z_, y_, slack_, probs_, values_, ray_;
    std::vector<std::uint8_t> active_;
    int candidate_ = -1, rounds_ = 0, failure_ = 0, max_iterations_ = 0;
    bool has_previous_ = false;

  private:
    void check_rows(const char* name, py::ssize_t size, py::ssize_t ndim) const {
        if (ndim != 1 || size != m_)
            throw py::value_error(std::string(name) + " must have shape (" + std::to_string(m_) +
                                  ",), one entry per inequality row");
    }

    // θ checked; z_u(θ), q(θ), h(θ) computed (shared by the candidates of one step).
    void prepare(const Array& theta) {
        if (theta.ndim() != 1 || theta.size() != d_)
            throw py::value_error("θ must have shape (" + std::to_string(d_) + ",)");
        const double* th = theta.data();
        for (int j = 0; j < d_; ++j)
            if (!std::isfinite(th[j])) throw py::value_error("θ has NaN or infinite entries");
        theta_ = th;
        zmap_.apply(z0_.data(), th, zu_.data());
        qmap_.apply(q0_.data(), th, q_.data());
        hmap_.apply(h0_.data(), th, h_.data());
        if (std::isnan(non_finite(zu_.data(), n_) + non_finite(q_.data(), n_) +
                       non_finite(h_.data(), m_)))
            throw py::value_error("θ is finite but so large that q(θ) or h(θ) overflows; "
                                  "check the units and scaling of θ");
    }

    // Solve on working_, certify, repair (at most `max_rounds`, the kernel's own by
    // default): the rounds used, or a failure code.
    int attempt(int candidate, int max_rounds = -1) {
        const int rounds = max_rounds < 0 ? max_rounds_ : max_rounds;
        for (int round = 0;; ++round) {
            const int solved = solve_working();
            if (solved < 0) return failure_ = solved;
            if (certify()) {
                accept(candidate);
                return rounds_ = round;
            }
            if (round == rounds) return failure_ = kUncertified;
            if (!repair()) return failure_ = kStuck;
        }
    }

    void accept(int candidate) {
        std::copy(working_.begin(), working_.end(), active_.begin());
        has_previous_ = true;
        candidate_ = candidate;
    }

    // The dual active-set method (dual_active_set.hpp) from working_, its answer certified;
    // a second pass from the set it ended on (fresh factor and slacks) when rounding in the
    // incremental slacks left the certificate short. rounds_: the iterations; the answer is
    // labelled `candidate` when the start was right (no iteration), else kActiveSet.
    int complete(int candidate) {
        smap_.apply(s0_.data(), theta_, su_.data());
        const double tolerance = 0.1 * tol_primal_;
        int total = 0;
        for (int pass = 0; pass < 2; ++pass) {
            const int code = dual_.run(su_.data(), working_.data(), tolerance, max_iterations_);
            if (code == kInfeasible) std::copy(dual_.ray_.begin(), dual_.ray_.end(), ray_.begin());
            if (code < 0) return failure_ = code;
            total += code;
            std::fill(working_.begin(), working_.end(), 0);
            std::copy(zu_.begin(), zu_.end(), z_.begin());
            std::fill(y_.begin(), y_.end(), 0.0);
            k_ = dual_.k_;
            for (int a = 0; a < k_; ++a) {
                const int i = dual_.index_[a];
                const double lam = dual_.lam_[a];
                index_[a] = i;
                working_[i] = 1;
                y_[i] = lam;
                axpy(-lam, gain_.data() + static_cast<size_t>(i) * n_, z_.data(), n_);
            }
            for (int refinement = 0; refinement <= 2; ++refinement) {
                if (certify()) {
                    accept(total == 0 ? candidate : kActiveSet);
                    return rounds_ = total;
                }
                refine();
            }
        }
        return failure_ = kUncertified;
    }

    // One step of iterative refinement of λ_W on an ill-conditioned S_WW: with the
    // residual e = h_W - G_W z of the rows held at equality, λ_W -= S_WW⁻¹ e and
    // z += M_W S_WW⁻¹ e (z stays z_u - M_W λ_W, so stationarity holds as before).
    void refine() {
        for (int a = 0; a < k_; ++a) {
            const int i = index_[a];
            lam_[a] = dot(G_.data() + static_cast<size_t>(i) * n_, z_.data(), n_) - h_[i];
        }
        dual_.solve_in_place(lam_.data());  // δ = S_WW⁻¹ (G_W z - h_W)
        for (int a = 0; a < k_; ++a) {
            const int i = index_[a];
            y_[i] += lam_[a];
            axpy(-lam_[a], gain_.data() + static_cast<size_t>(i) * n_, z_.data(), n_);
        }
    }

    // S_WW λ = -s_u,W by Cholesky (pivots checked), z = z_u - M_W λ, y_W = λ.
    int solve_working() {
        int k = 0;
        for (int i = 0; i < m_; ++i) {
            if (!working_[i]) continue;
            if (k == n_) return kTooMany;
            index_[k++] = i;
        }
        double* L = chol_.data();
        for (int a = 0; a < k; ++a) {
            const int ia = index_[a];
            const double* Srow = S_.data() + static_cast<size_t>(ia) * m_;
            for (int b = 0; b <= a; ++b) L[a * k + b] = Srow[index_[b]];
            // -s_u,i = G_i z_u - h_i
            lam_[a] = dot(G_.data() + static_cast<size_t>(ia) * n_, zu_.data(), n_) - h_[ia];
        }
        for (int j = 0; j < k; ++j) {  // L Lᵀ = S_WW in the lower triangle, row-major
            double* Lj = L + j * k;
            const double pivot = Lj[j] - dot(Lj, Lj, j);
            if (!(pivot > pivot_ * Lj[j])) return kDependent;  // Lj[j] still holds S_jj here
            Lj[j] = std::sqrt(pivot);
            for (int i = j + 1; i < k; ++i) {
                double* Li = L + i * k;
                Li[j] = (Li[j] - dot(Li, Lj, j)) / Lj[j];
            }
        }
        for (int i = 0; i < k; ++i)
            lam_[i] = (lam_[i] - dot(L + i * k, lam_.data(), i)) / L[i * k + i];
        for (int i = k - 1; i >= 0; --i) {
            double sum = lam_[i];
            for (int r = i + 1; r < k; ++r) sum -= L[r * k + i] * lam_[r];
            lam_[i] = sum / L[i * k + i];
        }
        std::copy(zu_.begin(), zu_.end(), z_.begin());
        std::fill(y_.begin(), y_.end(), 0.0);
        for (int a = 0; a < k; ++a) {
            axpy(-lam_[a], gain_.data() + static_cast<size_t>(index_[a]) * n_, z_.data(), n_);
            y_[index_[a]] = lam_[a];
        }
        k_ = k;
        return 0;
    }

    // The residuals of tmpc.qp.certificate (kkt_residuals' order, without the slack), and
    // whether they hold at the tolerances: the same test as Certificate.optimal.
    bool certify() {
        const double* z = z_.data();
        std::fill(Px_.begin(), Px_.end(), 0.0);
        gemv_columns(P_.data(), z, Px_.data(), n_, n_);  // P is symmetric: its rows are its columns
        Gmap_.apply(nullptr, z, Gx_.data());
        std::fill(Gty_.begin(), Gty_.end(), 0.0);
        double primal, Gx_inf, h_inf;
        slack_norms(h_.data(), Gx_.data(), slack_.data(), m_, primal, Gx_inf, h_inf);
        double dual_sign = 0.0, complementarity = 0.0, hy = 0.0, y_inf = 0.0;
        for (int a = 0; a < k_; ++a) {  // y vanishes outside the working set
            const int i = index_[a];
            const double yi = y_[i];
            dual_sign = std::max(dual_sign, -yi);
            y_inf = std::max(y_inf, std::fabs(yi));
            complementarity = std::max(complementarity, std::fabs(yi) * std::fabs(slack_[i]));
            hy += h_[i] * yi;
            axpy(yi, G_.data() + static_cast<size_t>(i) * n_, Gty_.data(), n_);
        }
        double n_norms[6];  // xPx, qx, |Px + q + Gᵀy|, |Px|, |q|, |Gᵀy|
        stationarity_norms(z, Px_.data(), q_.data(), Gty_.data(), n_, n_norms);
        const double xPx = n_norms[0], qx = n_norms[1], dual = n_norms[2];
        const double Px_inf = n_norms[3], q_inf = n_norms[4], Gty_inf = n_norms[5];
        const double objective = 0.5 * xPx + qx, gap = std::fabs(xPx + qx + hy);
        const double v[14] = {primal, dual, dual_sign, complementarity, gap, objective, h_inf,
                              Gx_inf, Px_inf, q_inf, Gty_inf, y_inf, std::fabs(qx), 0.0};
        std::copy(v, v + 14, values_.begin());
        // tmpc.qp.certificate.certificate_from_residuals / _bounds
        const double scale_obj = std::max(std::fabs(objective), 1.0), rel = tol_relative_;
        bound_primal_ = tol_primal_ + rel * std::max(h_inf, Gx_inf);
        bound_sign_ = tol_dual_ + rel * y_inf;
        const double bound_dual = tol_dual_ + rel * std::max({Px_inf, q_inf, Gty_inf});
        return primal <= bound_primal_ && dual <= bound_dual &&
               dual_sign <= bound_sign_ && complementarity <= tol_gap_ + rel * scale_obj &&
               gap <= tol_gap_ + rel * std::max(scale_obj, std::fabs(qx));
    }

    // A primal-dual active-set step: negative multipliers leave, violated rows join.
    bool repair() {
        bool changed = false;
        for (int i = 0; i < m_; ++i) {
            if (working_[i] && y_[i] < -bound_sign_) {
                working_[i] = 0;
                changed = true;
            } else if (!working_[i] && slack_[i] < -bound_primal_) {
                working_[i] = 1;
                changed = true;
            }
        }
        return changed;
    }

    double pivot_;
    int max_rounds_, k_ = 0;
    double tol_primal_ = 0, tol_dual_ = 0, tol_gap_ = 0, tol_relative_ = 0;
    double bound_primal_ = 0, bound_sign_ = 0;
    Vec P_, G_, gain_, S_, q0_, h0_, z0_, s0_, su_;
    ColumnMap qmap_, hmap_, zmap_, Gmap_, smap_;
    tmpc_active_set::DualActiveSet dual_;
    const double* theta_ = nullptr;
    std::vector<int> shift_, index_;
    Vec zu_, q_, h_, Gx_, Px_, Gty_, lam_, chol_;
    std::vector<std::uint8_t> working_;
    const ForwardEntry* forward_ = nullptr;
    py::object forward_owner_;
};

// A NumPy view of one of the kernel's buffers (kept alive by the Python object `self`):
// size 'n' (variables), 'm' (rows) or 'v' (the 14 residual values); bytes read as booleans.
template <typename T>
py::array view(py::object self, std::vector<T> RangeSpace::*buffer, char size) {
    RangeSpace& kernel = self.cast<RangeSpace&>();
    std::vector<T>& data = kernel.*buffer;
    const py::ssize_t count = size == 'n' ? kernel.n_ : size == 'm' ? kernel.m_ : 14;
    const py::dtype dtype =
        std::is_same_v<T, std::uint8_t> ? py::dtype("bool") : py::dtype::of<T>();
    return py::array(dtype, {count}, {static_cast<py::ssize_t>(sizeof(T))}, data.data(), self);
}

void register_range_space(py::module_& module) {
    py::class_<RangeSpace>(module, "RangeSpace",
                           "The range-space kernel (tmpc.qp.range_space.RangeSpaceKernel).")
        .def(py::init<const py::dict&, const py::tuple&, double, int, double>(),
             py::arg("arrays"), py::arg("tolerances"), py::arg("pivot_tolerance"),
             py::arg("max_rounds"), py::arg("max_density"))
        .def("solve_mask", &RangeSpace::solve_mask, py::arg("theta"), py::arg("mask"),
             py::arg("candidate"))
        .def("solve_probabilities", &RangeSpace::solve_probabilities, py::arg("theta"),
             py::arg("probabilities"), py::arg("threshold"), py::arg("candidate"))
        .def("solve_complete", &RangeSpace::solve_complete, py::arg("theta"), py::arg("mask"),
             py::arg("candidate"))
        .def("step", &RangeSpace::step, py::arg("theta"), py::arg("use_previous"),
             py::arg("threshold"), py::arg("complete") = true)
        .def("set_forward", &RangeSpace::set_forward, py::arg("forward"))
        .def("reset", &RangeSpace::reset)
        .def_property_readonly("z", [](py::object s) { return view(s, &RangeSpace::z_, 'n'); })
        .def_property_readonly("y", [](py::object s) { return view(s, &RangeSpace::y_, 'm'); })
        .def_property_readonly("slack",
                               [](py::object s) { return view(s, &RangeSpace::slack_, 'm'); })
        .def_property_readonly("probabilities",
                               [](py::object s) { return view(s, &RangeSpace::probs_, 'm'); })
        .def_property_readonly("ray",
                               [](py::object s) { return view(s, &RangeSpace::ray_, 'm'); })
        .def_property_readonly("values",
                               [](py::object s) { return view(s, &RangeSpace::values_, 'v'); })
        .def_property_readonly("active",
                               [](py::object s) { return view(s, &RangeSpace::active_, 'm'); })
        .def_readonly("candidate", &RangeSpace::candidate_)
        .def_readonly("rounds", &RangeSpace::rounds_)
        .def_readonly("failure", &RangeSpace::failure_)
        .def_readwrite("max_iterations", &RangeSpace::max_iterations_)
        .def_readonly("has_previous", &RangeSpace::has_previous_);
}
