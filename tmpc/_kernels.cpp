// Hot-path kernels of tmpc's execution loop, each one pass over the data.
//
// The NumPy reference implementations live beside their callers
// (tmpc/certificate.py: _residuals_numpy, tmpc/solvers/twosided.py: row_layout_numpy)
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

// Dot product with four independent accumulators (lets the compiler pipeline it
// without -ffast-math, which a single running sum would need).
inline double dot(const double* a, const double* b, py::ssize_t size) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    py::ssize_t j = 0;
    for (; j + 4 <= size; j += 4) {
        s0 += a[j] * b[j];
        s1 += a[j + 1] * b[j + 1];
        s2 += a[j + 2] * b[j + 2];
        s3 += a[j + 3] * b[j + 3];
    }
    for (; j < size; ++j) s0 += a[j] * b[j];
    return (s0 + s1) + (s2 + s3);
}

// One pass over a row-major (rows x cols) M: mx = M x (returns max |mx_i|), t = M^T w.
double matvec_both(const double* M, const double* x, const double* w, double* mx, double* t,
                   py::ssize_t rows, py::ssize_t cols) {
    std::fill(t, t + cols, 0.0);
    double largest = 0.0;
    for (py::ssize_t i = 0; i < rows; ++i) {
        const double* row = M + i * cols;
        mx[i] = dot(row, x, cols);
        largest = std::max(largest, std::fabs(mx[i]));
        const double wi = w[i];
        if (wi != 0.0) {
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

// Two-sided layout of one-sided rows (see tmpc/solvers/twosided.py: row_layout_numpy).
// Returns (n_bounds, bound_rows, bound_columns, bound_coefficients, bound_upper,
//          primary_rows, secondary_rows, secondary_slot, constraint, side, scale).
py::tuple row_layout(const Index& bound_column, const Vector& bound_coefficient,
                     const Index& pair, py::ssize_t n) {
    const py::ssize_t m = bound_column.size();
    check_size("bound_coefficient", bound_coefficient.size(), m);
    check_size("pair", pair.size(), m);
    const std::int64_t* column = bound_column.data();
    const double* coefficient = bound_coefficient.data();
    const std::int64_t* partner = pair.data();
    std::vector<std::int64_t> bound_rows, primary_rows, secondary_rows;
    for (py::ssize_t r = 0; r < m; ++r) {
        if (column[r] >= 0) {
            bound_rows.push_back(r);
            continue;
        }
        const std::int64_t other = partner[r];
        const bool paired = other >= 0 && other < m && column[other] < 0;
        if (!paired || r < other) {
            primary_rows.push_back(r);
        } else {
            secondary_rows.push_back(r);
        }
    }
    const py::ssize_t n_bounds = bound_rows.empty() ? 0 : n;
    Index constraint(m), side(m);
    Vector scale(m);
    std::int64_t* c = constraint.mutable_data();
    std::int64_t* sd = side.mutable_data();
    double* sc = scale.mutable_data();
    const auto nb = static_cast<py::ssize_t>(bound_rows.size());
    Index b_rows(nb), b_columns(nb);
    Vector b_coefficients(nb);
    py::array_t<bool> b_upper(nb);
    for (py::ssize_t k = 0; k < nb; ++k) {
        const std::int64_t r = bound_rows[k];
        const double a = coefficient[r];
        b_rows.mutable_data()[k] = r;
        b_columns.mutable_data()[k] = column[r];
        b_coefficients.mutable_data()[k] = a;
        b_upper.mutable_data()[k] = a > 0;
        c[r] = column[r];
        sd[r] = a > 0 ? 1 : -1;
        sc[r] = std::fabs(a);
    }
    const auto np_ = static_cast<py::ssize_t>(primary_rows.size());
    Index p_rows(np_);
    for (py::ssize_t k = 0; k < np_; ++k) {
        const std::int64_t r = primary_rows[k];
        p_rows.mutable_data()[k] = r;
        c[r] = n_bounds + k;
        sd[r] = 1;
        sc[r] = 1.0;
    }
    const auto ns = static_cast<py::ssize_t>(secondary_rows.size());
    Index s_rows(ns), s_slot(ns);
    for (py::ssize_t k = 0; k < ns; ++k) {
        const std::int64_t r = secondary_rows[k];
        s_rows.mutable_data()[k] = r;
        c[r] = c[partner[r]];
        s_slot.mutable_data()[k] = c[r] - n_bounds;
        sd[r] = -1;
        sc[r] = 1.0;
    }
    return py::make_tuple(n_bounds, b_rows, b_columns, b_coefficients, b_upper, p_rows, s_rows,
                          s_slot, constraint, side, scale);
}

PYBIND11_MODULE(_kernels, module) {
    module.doc() = "tmpc's hot-path kernels: KKT residuals and the two-sided row layout.";
    module.def("kkt_residuals", &kkt_residuals, py::arg("P"), py::arg("q"), py::arg("G"),
               py::arg("h"), py::arg("x"), py::arg("y"), py::arg("A") = py::none(),
               py::arg("b") = py::none(), py::arg("y_eq") = py::none());
    module.def("row_layout", &row_layout, py::arg("bound_column"), py::arg("bound_coefficient"),
               py::arg("pair"), py::arg("n"));
}
