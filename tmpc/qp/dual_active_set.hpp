// The dual active-set method on the range-space data (Goldfarb–Idnani), warm-started from
// any working set: the math is in tmpc/qp/range_space.py, the NumPy reference that the
// tests compare this with in tmpc/qp/range_space_ref.py (dual_active_set).
//
// With λ ≥ 0 the multipliers of the rows, the slacks are s = s_u(θ) + S λ (S = G P⁻¹ Gᵀ);
// the optimum is the point with s ≥ 0, λ ≥ 0, sᵀλ = 0. The method keeps a working set W
// with s_W = 0 and λ_W ≥ 0 (dual feasible) and a Cholesky factor L Lᵀ = S_WW, updated by
// one row when a row joins (a forward solve) and by Givens rotations when one leaves.
// Each iteration takes the most violated row p (s_p < 0), moves along the dual direction
// that raises λ_p while s_W stays 0, and either adds p (a full step: s_p reaches 0) or
// drops the first row of W whose multiplier reaches 0 (a partial step). A direction along
// which λ_p grows forever while s_p stays negative is a Farkas ray r ≥ 0 with Gᵀr = 0 and
// hᵀr < 0: the QP is infeasible. After two steps of length zero in a row (a degenerate
// vertex), the entering and leaving rows are chosen by the smallest index (Bland's rule),
// which cannot cycle; an iteration cap bounds the call in any case.
//
// Header-only, included by range_space_ext.cpp; no allocation per call (every buffer is
// sized once by init()).

#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace tmpc_active_set {

constexpr int kInfeasible = -5, kIterationCap = -6, kNumerical = -7;

class DualActiveSet {
  public:
    // S: m x m, row-major, symmetric PSD; rows of W must keep S_WW's pivots above
    // `pivot` times their diagonal entry; at most n rows (the rank of S is at most n).
    void init(const double* S, int m, int n, double pivot) {
        S_ = S, m_ = m, n_ = n, pivot_ = pivot;
        L_.assign(static_cast<size_t>(n) * n, 0.0);
        index_.assign(n, 0), lam_.assign(n + 1, 0.0), v_.assign(n + 1, 0.0), l_.assign(n, 0.0);
        slack_.assign(m, 0.0), ray_.assign(m, 0.0), in_.assign(m, 0);
    }

    // From the rows `start` (m flags) to the optimum for the unconstrained slacks `su`:
    // the iterations (rows added or dropped), or kInfeasible (ray_ holds the ray),
    // kIterationCap or kNumerical. `tolerance`: how negative a slack must be to enter.
    int run(const double* su, const std::uint8_t* start, double tolerance, int max_iterations) {
        su_ = su;
        int iterations = 0, degenerate = 0, entering = -1;
        if (!start_from(start, iterations)) return kNumerical;
        double lam_p = 0.0;
        for (;;) {
            if (entering < 0) {
                entering = most_violated(tolerance, degenerate >= 2);
                if (entering < 0) return iterations;
                lam_p = 0.0;
            }
            if (++iterations > max_iterations) return kIterationCap;
            const int p = entering;
            const double Spp = S_[static_cast<size_t>(p) * m_ + p];
            const double schur = pivot_of(p);
            const bool dependent = !(schur > pivot_ * Spp);
            const double full = dependent ? kInf : -slack_[p] / schur;
            int block = -1;
            double partial = kInf;
            for (int a = 0; a < k_; ++a) {  // the first multiplier to reach zero
                if (v_[a] <= 0.0) continue;
                const double t = lam_[a] / v_[a];
                if (block < 0 || t < partial || (t == partial && index_[a] < index_[block])) {
                    partial = t;
                    block = a;
                }
            }
            if (dependent && block < 0) return farkas_ray(p);
            const double t = std::min(full, partial);
            if (!std::isfinite(t)) return kNumerical;
            degenerate = t <= 0.0 ? degenerate + 1 : 0;
            move(p, t);
            lam_p += t;
            if (full <= partial) {  // s_p reaches zero: p joins W
                if (!append(p, schur)) return kNumerical;
                lam_[k_ - 1] = lam_p;
                slack_[p] = 0.0;
                entering = -1;
            } else {  // a multiplier of W reaches zero first: its row leaves, p stays next
                lam_[block] = 0.0;
                remove(block);
            }
        }
    }

    // s = s_u + S_:W λ_W, recomputed (the iterations update it incrementally).
    void refresh_slack() {
        std::copy(su_, su_ + m_, slack_.begin());
        for (int a = 0; a < k_; ++a) axpy(lam_[a], row(index_[a]), slack_.data(), m_);
        for (int a = 0; a < k_; ++a) slack_[index_[a]] = 0.0;
    }

    // b := S_WW⁻¹ b (k entries, in the order of index_) with the current factor.
    void solve_in_place(double* b) {
        for (int a = 0; a < k_; ++a) b[a] = (b[a] - dot(L(a), b, a)) / L(a)[a];
        for (int a = k_ - 1; a >= 0; --a) {
            double sum = b[a];
            for (int r = a + 1; r < k_; ++r) sum -= L(r)[a] * b[r];
            b[a] = sum / L(a)[a];
        }
    }

    int k_ = 0;
    std::vector<int> index_;  // the rows of W, in the order of L's rows
    std::vector<double> lam_, slack_, ray_;

  private:
    static constexpr double kInf = std::numeric_limits<double>::infinity();

    static double dot(const double* a, const double* b, int size) {
        double sum = 0.0;
        for (int j = 0; j < size; ++j) sum += a[j] * b[j];
        return sum;
    }

    static void axpy(double a, const double* x, double* y, int size) {
        for (int j = 0; j < size; ++j) y[j] += a * x[j];
    }

    const double* row(int i) const { return S_ + static_cast<size_t>(i) * m_; }
    double* L(int a) { return L_.data() + static_cast<size_t>(a) * n_; }

    // W := the independent rows of `start` (in row order), then drop rows with λ < 0 until
    // none is left (each pass refactors: it removes at least one row); slacks computed.
    // `dropped`: the rows of `start` left out (they count as iterations).
    bool start_from(const std::uint8_t* start, int& dropped) {
        std::fill(in_.begin(), in_.end(), 0);
        k_ = 0;
        int given = 0;
        for (int i = 0; i < m_; ++i) given += start[i] != 0;
        for (int i = 0; i < m_ && k_ < n_; ++i) {
            if (!start[i]) continue;
            const double schur = pivot_of(i);
            if (schur > pivot_ * row(i)[i]) append(i, schur);  // a dependent row is left out
        }
        for (int pass = 0; pass <= n_; ++pass) {
            solve_multipliers();
            int kept = 0;
            for (int a = 0; a < k_; ++a) kept += lam_[a] >= 0.0;
            if (kept == k_) {
                refresh_slack();
                dropped = given - k_;
                return true;
            }
            refactor_keeping_nonnegative();
        }
        return false;
    }

    // λ_W from S_WW λ_W = -s_u,W with the current factor.
    void solve_multipliers() {
        for (int a = 0; a < k_; ++a) {
            double sum = -su_[index_[a]];
            const double* La = L(a);
            for (int b = 0; b < a; ++b) sum -= La[b] * lam_[b];
            lam_[a] = sum / La[a];
        }
        for (int a = k_ - 1; a >= 0; --a) {
            double sum = lam_[a];
            for (int r = a + 1; r < k_; ++r) sum -= L(r)[a] * lam_[r];
            lam_[a] = sum / L(a)[a];
        }
    }

    void refactor_keeping_nonnegative() {
        int kept = 0;
        for (int a = 0; a < k_; ++a)
            if (lam_[a] >= 0.0) index_[kept++] = index_[a];
            else in_[index_[a]] = 0;
        const int count = kept;
        k_ = 0;
        for (int a = 0; a < count; ++a) {
            const int i = index_[a];
            in_[i] = 0;
            append(i, pivot_of(i));  // a subset of independent rows stays independent
        }
    }

    // The squared Cholesky pivot row i would add to L (direction(i) computed on the way).
    double pivot_of(int i) {
        direction(i);
        return row(i)[i] - dot(l_.data(), l_.data(), k_);
    }

    // l = L⁻¹ S_W,p and v = L⁻ᵀ l = S_WW⁻¹ S_W,p (the change of λ_W per unit of λ_p is -v).
    void direction(int p) {
        const double* Sp = row(p);
        for (int a = 0; a < k_; ++a) l_[a] = (Sp[index_[a]] - dot(L(a), l_.data(), a)) / L(a)[a];
        for (int a = k_ - 1; a >= 0; --a) {
            double sum = l_[a];
            for (int r = a + 1; r < k_; ++r) sum -= L(r)[a] * v_[r];
            v_[a] = sum / L(a)[a];
        }
    }

    // The row p joins: L gains the row (lᵀ, √schur) (l from the last direction(p)).
    bool append(int p, double schur) {
        if (k_ == n_ || !(schur > 0.0)) return false;
        double* Lk = L(k_);
        std::copy(l_.begin(), l_.begin() + k_, Lk);
        Lk[k_] = std::sqrt(schur);
        index_[k_] = p;
        in_[p] = 1;
        ++k_;
        return true;
    }

    // Row `pos` of W leaves: its row of L goes, and Givens rotations on the columns
    // (j, j + 1), j >= pos, bring the rows below back to lower-triangular form.
    void remove(int pos) {
        in_[index_[pos]] = 0;
        for (int a = pos; a + 1 < k_; ++a) {
            index_[a] = index_[a + 1];
            lam_[a] = lam_[a + 1];
            std::copy(L(a + 1), L(a + 1) + a + 2, L(a));
        }
        --k_;
        for (int j = pos; j < k_; ++j) {
            double* Lj = L(j);
            const double a = Lj[j], b = Lj[j + 1], rho = std::hypot(a, b);
            const double c = a / rho, s = b / rho;
            for (int r = j; r < k_; ++r) {
                double* Lr = L(r);
                const double x = Lr[j], y = Lr[j + 1];
                Lr[j] = c * x + s * y;
                Lr[j + 1] = -s * x + c * y;
            }
            Lj[j + 1] = 0.0;
        }
    }

    // λ_W -= t v, and s += t (S_:p - S_:W v): the slacks along the step.
    void move(int p, double t) {
        if (t == 0.0) return;
        for (int a = 0; a < k_; ++a) lam_[a] -= t * v_[a];
        axpy(t, row(p), slack_.data(), m_);
        for (int a = 0; a < k_; ++a) axpy(-t * v_[a], row(index_[a]), slack_.data(), m_);
        for (int a = 0; a < k_; ++a) slack_[index_[a]] = 0.0;
        for (int a = 0; a < k_; ++a) lam_[a] = std::max(lam_[a], 0.0);  // rounding below 0
    }

    // The row outside W with the most negative slack (or, by Bland's rule, the first
    // one below -tolerance); -1 when none is.
    int most_violated(double tolerance, bool bland) const {
        int best = -1;
        double worst = -tolerance;
        for (int i = 0; i < m_; ++i) {
            if (in_[i] || !(slack_[i] < -tolerance)) continue;
            if (bland) return i;
            if (slack_[i] < worst) {
                worst = slack_[i];
                best = i;
            }
        }
        return best;
    }

    // r_p = 1, r_W = -v (the direction of λ): r ≥ 0 with rᵀ S r = 0, so Gᵀ r = 0, and
    // hᵀ r = rᵀ s = s_p < 0 (s_W = 0).
    int farkas_ray(int p) {
        std::fill(ray_.begin(), ray_.end(), 0.0);
        ray_[p] = 1.0;
        for (int a = 0; a < k_; ++a) ray_[index_[a]] = -v_[a];
        return kInfeasible;
    }

    const double* S_ = nullptr;
    const double* su_ = nullptr;
    int m_ = 0, n_ = 0;
    double pivot_ = 0.0;
    std::vector<double> L_, v_, l_;
    std::vector<std::uint8_t> in_;
};

}  // namespace tmpc_active_set
