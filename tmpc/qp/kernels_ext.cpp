// Hot-path kernels of tmpc's execution loop, each one pass over the data.
//
// The range-space kernel of any working set (tmpc.qp._kernels.RangeSpace) is in
// range_space_ext.cpp, compiled into the same module.
//
// The NumPy reference implementations live beside their callers
// (tmpc/qp/certificate.py: _residuals_numpy, tmpc/qp/twosided.py: *_numpy,
// tmpc/qp/program.py: RowMetadata.select_numpy)
// and the tests check that both agree. These exist because the execution loop
// verifies every answer and rebuilds a reduced problem at every MPC step: a
// dozen NumPy calls of ~1 us each would cost more than the solver they wrap.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace py = pybind11;

using Vector = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Index = py::array_t<std::int64_t, py::array::c_style | py::array::forcecast>;

namespace {

void check_size(const char* name, py::ssize_t got, py::ssize_t want) {
    if (got != want) {
        throw py::value_error(std::string(name) + " has " + std::to_string(got) +
                              " entries, expected " + std::to_string(want));
    }
}

void check_finite(const char* name, const double* v, py::ssize_t size) {
    for (py::ssize_t i = 0; i < size; ++i) {
        if (!std::isfinite(v[i])) {
            throw py::value_error(std::string(name) +
                                  " has NaN or infinite entries: it is not a solution");
        }
    }
}

// Vector widths chosen at run time for the CPU at hand (GCC function multiversioning):
// the same binary runs everywhere, and uses AVX2/AVX-512 where present.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
#define TMPC_MULTIVERSION __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define TMPC_MULTIVERSION
#endif

// Dot product; the simd reduction lets the compiler vectorise it without
// -ffast-math (which would also drop the NaN checks this file relies on).
inline double dot(const double* a, const double* b, py::ssize_t size) {
    double sum = 0.0;
#pragma omp simd reduction(+ : sum)
    for (py::ssize_t j = 0; j < size; ++j) sum += a[j] * b[j];
    return sum;
}

// One pass over a row-major (rows x cols) M: mx = M x (returns max |mx_i|), t = M^T w.
TMPC_MULTIVERSION double matvec_both(const double* M, const double* x, const double* w, double* mx, double* t,
                   py::ssize_t rows, py::ssize_t cols) {
    std::fill(t, t + cols, 0.0);
    double largest = 0.0;
    for (py::ssize_t i = 0; i < rows; ++i) {
        const double* row = M + i * cols;
        mx[i] = dot(row, x, cols);
        largest = std::max(largest, std::fabs(mx[i]));
        const double wi = w[i];
        if (wi != 0.0) {
#pragma omp simd
            for (py::ssize_t j = 0; j < cols; ++j) t[j] += row[j] * wi;
        }
    }
    return largest;
}

double max_abs(const double* v, py::ssize_t size) {
    double largest = 0.0;
    for (py::ssize_t i = 0; i < size; ++i) largest = std::max(largest, std::fabs(v[i]));
    return largest;
}

}  // namespace

// KKT residuals of (x, y, y_eq) for min 1/2 x'Px + q'x s.t. Gx <= h, Ax = b.
// Returns (slack, primal, stationarity, dual_sign, complementarity, |gap|, objective,
//          |h|, |Gx|, |Px|, |q|, |G'y|, |y|, |q'x|, eq_scale) with |.| the max norm.
py::tuple kkt_residuals(const Vector& P, const Vector& q, const Vector& G, const Vector& h,
                        const Vector& x, const Vector& y, py::object A_obj, py::object b_obj,
                        py::object y_eq_obj) {
    const py::ssize_t n = q.size();
    const py::ssize_t m = h.size();
    check_size("P", P.size(), n * n);
    check_size("G", G.size(), m * n);
    check_size("x", x.size(), n);
    check_size("y", y.size(), m);
    const double* xp = x.data();
    const double* yp = y.data();
    const double* qp = q.data();
    const double* hp = h.data();
    check_finite("x", xp, n);
    check_finite("y", yp, m);
    std::vector<double> Px(n), gradient(n), Gty(n), zeros(n, 0.0), scratch(n);
    Vector slack(m);
    double* s = slack.mutable_data();
    double xPx = 0.0, qx = 0.0, hy = 0.0;
    double primal = 0.0, dual_sign = 0.0, complementarity = 0.0, eq_scale = 0.0;
    const double Px_inf = matvec_both(P.data(), xp, zeros.data(), Px.data(), scratch.data(), n, n);
    for (py::ssize_t j = 0; j < n; ++j) {
        xPx += xp[j] * Px[j];
        qx += qp[j] * xp[j];
    }
    const double Gx_inf = matvec_both(G.data(), xp, yp, s, Gty.data(), m, n);
    for (py::ssize_t i = 0; i < m; ++i) {
        const double slack_i = hp[i] - s[i];
        s[i] = slack_i;
        primal = std::max(primal, -slack_i);
        dual_sign = std::max(dual_sign, -yp[i]);
        complementarity = std::max(complementarity, std::fabs(yp[i]) * std::fabs(slack_i));
        hy += hp[i] * yp[i];
    }
    for (py::ssize_t j = 0; j < n; ++j) gradient[j] = Px[j] + qp[j] + Gty[j];
    double gap = xPx + qx + hy;
    if (!A_obj.is_none()) {
        Vector A = A_obj.cast<Vector>();
        Vector b = b_obj.cast<Vector>();
        const py::ssize_t p = b.size();
        check_size("A", A.size(), p * n);
        std::vector<double> y_eq(p, 0.0), Ax(p), Aty(n);
        if (!y_eq_obj.is_none()) {
            Vector given = y_eq_obj.cast<Vector>();
            check_size("y_eq", given.size(), p);
            check_finite("y_eq", given.data(), p);
            std::copy(given.data(), given.data() + p, y_eq.begin());
        }
        matvec_both(A.data(), xp, y_eq.data(), Ax.data(), Aty.data(), p, n);
        double by = 0.0;
        for (py::ssize_t i = 0; i < p; ++i) {
            primal = std::max(primal, std::fabs(Ax[i] - b.data()[i]));
            by += b.data()[i] * y_eq[i];
        }
        for (py::ssize_t j = 0; j < n; ++j) gradient[j] += Aty[j];
        gap += by;
        eq_scale = std::max(max_abs(b.data(), p), max_abs(Aty.data(), n));
    }
    return py::make_tuple(slack, primal, max_abs(gradient.data(), n), dual_sign, complementarity,
                          std::fabs(gap), 0.5 * xPx + qx, max_abs(hp, m), Gx_inf, Px_inf,
                          max_abs(qp, n), max_abs(Gty.data(), n), max_abs(yp, m), std::fabs(qx),
                          eq_scale);
}

// One-sided rows G z <= h merged into DAQP/qpOASES-style limits (see
// tmpc/qp/twosided.py: to_two_sided_numpy for the reference and the rules).
// Returns (n_bounds, upper, lower, primary_rows, constraint, side, scale), where
// upper/lower hold the n_bounds simple-bound limits first, then one entry per
// general (primary) row; missing limits are +-infinity.
py::tuple two_sided(const Vector& h, const Index& bound_column, const Vector& bound_coefficient,
                    const Index& pair, py::ssize_t n, double infinity) {
    const py::ssize_t m = h.size();
    check_size("bound_column", bound_column.size(), m);
    check_size("bound_coefficient", bound_coefficient.size(), m);
    check_size("pair", pair.size(), m);
    const std::int64_t* column = bound_column.data();
    const double* coefficient = bound_coefficient.data();
    const std::int64_t* partner = pair.data();
    const double* hp = h.data();
    bool any_bound = false;
    py::ssize_t n_general = 0;
    for (py::ssize_t r = 0; r < m; ++r) {
        if (column[r] >= 0) {
            any_bound = true;
            continue;
        }
        const std::int64_t other = partner[r];
        const bool paired = other >= 0 && other < m && column[other] < 0;
        if (!paired || r < other) ++n_general;
    }
    const py::ssize_t n_bounds = any_bound ? n : 0;
    Vector upper(n_bounds + n_general), lower(n_bounds + n_general);
    Index primary_rows(n_general), constraint(m), side(m);
    Vector scale(m);
    double* up = upper.mutable_data();
    double* lo = lower.mutable_data();
    std::int64_t* primary = primary_rows.mutable_data();
    std::int64_t* c = constraint.mutable_data();
    std::int64_t* sd = side.mutable_data();
    double* sc = scale.mutable_data();
    std::fill(up, up + n_bounds + n_general, infinity);
    std::fill(lo, lo + n_bounds + n_general, -infinity);
    py::ssize_t k = 0;
    for (py::ssize_t r = 0; r < m; ++r) {  // bounds and primary rows
        if (column[r] >= 0) {
            const double a = coefficient[r];
            const double limit = hp[r] / a;
            c[r] = column[r];
            sd[r] = a > 0 ? 1 : -1;
            sc[r] = std::fabs(a);
            if (a > 0) up[column[r]] = limit; else lo[column[r]] = limit;
            continue;
        }
        const std::int64_t other = partner[r];
        const bool paired = other >= 0 && other < m && column[other] < 0;
        if (!paired || r < other) {
            primary[k] = r;
            c[r] = n_bounds + k;
            sd[r] = 1;
            sc[r] = 1.0;
            up[n_bounds + k] = hp[r];
            ++k;
        }
    }
    for (py::ssize_t r = 0; r < m; ++r) {  // negated partners set the lower limits
        if (column[r] >= 0) continue;
        const std::int64_t other = partner[r];
        const bool paired = other >= 0 && other < m && column[other] < 0;
        if (paired && r > other) {
            c[r] = c[other];
            sd[r] = -1;
            sc[r] = 1.0;
            lo[c[r]] = -hp[r];
        }
    }
    return py::make_tuple(n_bounds, upper, lower, primary_rows, constraint, side, scale);
}

// Row metadata of the rows `index` of a QP: (stage, side, pair, bound_column,
// bound_coefficient), pairs renumbered and broken when one side is dropped.
py::tuple select_rows(const Index& index, const Index& stage, const Index& side,
                      const Index& pair, const Index& bound_column,
                      const Vector& bound_coefficient) {
    const py::ssize_t m = stage.size();
    const py::ssize_t k = index.size();
    const std::int64_t* rows = index.data();
    std::vector<std::int64_t> position(m, -1);
    for (py::ssize_t i = 0; i < k; ++i) {
        if (rows[i] < 0 || rows[i] >= m) throw py::index_error("row index out of range");
        position[rows[i]] = i;
    }
    Index new_stage(k), new_side(k), new_pair(k), new_column(k);
    Vector new_coefficient(k);
    for (py::ssize_t i = 0; i < k; ++i) {
        const std::int64_t r = rows[i];
        const std::int64_t other = pair.data()[r];
        const std::int64_t moved = other >= 0 ? position[other] : -1;
        new_stage.mutable_data()[i] = stage.data()[r];
        new_pair.mutable_data()[i] = moved;
        new_side.mutable_data()[i] = moved >= 0 ? side.data()[r] : 0;
        new_column.mutable_data()[i] = bound_column.data()[r];
        new_coefficient.mutable_data()[i] = bound_coefficient.data()[r];
    }
    return py::make_tuple(new_stage, new_side, new_pair, new_column, new_coefficient);
}

// Per constraint: +1 upper side guessed active, -1 lower, 0 inactive (upper wins).
py::array_t<std::int8_t> working_set(const py::array_t<bool, py::array::c_style | py::array::forcecast>& active,
                                     const Index& constraint, const Index& side, py::ssize_t size) {
    const py::ssize_t m = active.size();
    check_size("constraint", constraint.size(), m);
    py::array_t<std::int8_t> status(size);
    std::int8_t* out = status.mutable_data();
    std::fill(out, out + size, 0);
    for (py::ssize_t r = 0; r < m; ++r) {
        if (!active.data()[r]) continue;
        const std::int64_t c = constraint.data()[r];
        if (side.data()[r] > 0) out[c] = 1; else if (out[c] == 0) out[c] = -1;
    }
    return status;
}

// Per-row duals y >= 0 from signed multipliers (positive when the upper side binds).
Vector row_duals(const Vector& signed_multipliers, const Index& constraint, const Index& side,
                 const Vector& scale) {
    const py::ssize_t m = constraint.size();
    Vector y(m);
    double* out = y.mutable_data();
    for (py::ssize_t r = 0; r < m; ++r) {
        const double value = signed_multipliers.data()[constraint.data()[r]] * side.data()[r];
        out[r] = value > 0.0 ? value / scale.data()[r] : 0.0;
    }
    return y;
}

// The range-space kernel of any working set (range_space_ext.cpp).
void register_range_space(py::module_& module);

PYBIND11_MODULE(_kernels, module) {
    module.doc() = "tmpc's hot-path kernels: KKT residuals, two-sided form, row selection, "
                   "the range-space kernel (the analytic path).";
    register_range_space(module);
    module.def("kkt_residuals", &kkt_residuals, py::arg("P"), py::arg("q"), py::arg("G"),
               py::arg("h"), py::arg("x"), py::arg("y"), py::arg("A") = py::none(),
               py::arg("b") = py::none(), py::arg("y_eq") = py::none());
    module.def("two_sided", &two_sided, py::arg("h"), py::arg("bound_column"),
               py::arg("bound_coefficient"), py::arg("pair"), py::arg("n"), py::arg("infinity"));
    module.def("select_rows", &select_rows, py::arg("index"), py::arg("stage"), py::arg("side"),
               py::arg("pair"), py::arg("bound_column"), py::arg("bound_coefficient"));
    module.def("working_set", &working_set, py::arg("active"), py::arg("constraint"),
               py::arg("side"), py::arg("size"));
    module.def("row_duals", &row_duals, py::arg("signed_multipliers"), py::arg("constraint"),
               py::arg("side"), py::arg("scale"));
}
