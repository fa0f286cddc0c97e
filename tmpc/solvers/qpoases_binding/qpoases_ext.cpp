// tmpc's own binding of qpOASES (the libqpOASES 3.2 shipped by cmeel-qpoases).
//
// qpOASES solves   min 1/2 x'Hx + g'x   s.t.  lb <= x <= ub,  lbA <= A x <= ubA
// with a parametric (online) active-set method. The binding exposes three ways
// of starting it:
//
//   * cold:        Solver.init(H, g, A, lb, ub, lbA, ubA, max_wsr)
//   * warm:        the same with an initial working set (guessed status of each
//                  bound and constraint: -1 lower, +1 upper, 0 inactive) and/or
//                  a primal/dual start (QProblem::init's xOpt, yOpt,
//                  guessedBounds, guessedConstraints arguments);
//   * hot start:   Solver.hotstart(g, lb, ub, lbA, ubA, max_wsr): new vectors,
//                  same H and A, starting from the previous working set and
//                  reusing its factorisation (QProblem::hotstart).
//
// Bound-only problems (nC == 0) use QProblemB (unless asked not to), the others
// QProblem. qpOASES
// keeps shallow pointers to H and A, so the Solver owns copies of both for as
// long as hot starts may follow. Printing is always off (PL_NONE). Duals follow
// qpOASES' sign convention: H x + g = y_bounds + A' y_constraints, positive at
// an active lower limit, negative at an active upper limit.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <qpOASES.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

namespace py = pybind11;
using qpOASES::int_t;
using qpOASES::real_t;

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Status = py::array_t<int, py::array::c_style | py::array::forcecast>;

namespace {

// What one init/hotstart call returns.
struct Result {
    py::array_t<double> x;            // (nV,) primal solution, NaN when not solved
    py::array_t<double> y;            // (nV + nC,) duals, NaN when not solved
    py::array_t<double> working_set;  // (nV + nC,) -1 lower, +1 upper, 0 inactive
    int return_value = 0;             // qpOASES::returnValue of the call
    std::string message;              // qpOASES' text for return_value
    int nwsr = 0;                     // working-set recalculations performed
    double cpu_time = 0.0;            // seconds, measured by qpOASES
    double objective = std::numeric_limits<double>::quiet_NaN();
    bool solved = false;              // qpOASES reports the QP solved
    bool infeasible = false;          // qpOASES detected primal infeasibility
    bool unbounded = false;           // qpOASES detected unboundedness
    bool regularised = false;         // qpOASES solved with H + eps I (H was singular)
};

const double* data_or_null(const std::optional<Array>& value, py::ssize_t size, const char* name) {
    if (!value) return nullptr;
    if (value->ndim() != 1 || value->shape(0) != size) {
        throw std::invalid_argument(std::string(name) + " must have shape (" +
                                    std::to_string(size) + ",)");
    }
    return value->data();
}

void check_matrix(const Array& value, py::ssize_t rows, py::ssize_t cols, const char* name) {
    if (value.ndim() != 2 || value.shape(0) != rows || value.shape(1) != cols) {
        throw std::invalid_argument(std::string(name) + " must have shape (" +
                                    std::to_string(rows) + ", " + std::to_string(cols) + ")");
    }
}

// qpOASES' message handler is global, and every new QProblem resets it to visible:
// hide everything right before each call.
void silence() {
    qpOASES::MessageHandling* handler = qpOASES::getGlobalMessageHandler();
    handler->setErrorVisibilityStatus(qpOASES::VS_HIDDEN);
    handler->setWarningVisibilityStatus(qpOASES::VS_HIDDEN);
    handler->setInfoVisibilityStatus(qpOASES::VS_HIDDEN);
}

// qpOASES detects an identity Hessian (HST_IDENTITY) and then, with regularisation
// enabled (the mpc preset), fails any init from a guessed working set with active
// bounds (RET_INIT_FAILED after nWSR iterations; measured with qpOASES 3.2.2). The
// identity is positive definite: say so, and let qpOASES detect everything else.
qpOASES::HessianType hessian_type(const std::vector<double>& H, int n) {
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
            if (H[static_cast<size_t>(i) * n + j] != (i == j ? 1.0 : 0.0)) {
                return qpOASES::HST_UNKNOWN;
            }
        }
    }
    return qpOASES::HST_POSDEF;
}

template <typename Set>
std::unique_ptr<Set> guessed_set(const std::optional<Status>& value, int_t size, const char* name) {
    if (!value) return nullptr;
    if (value->ndim() != 1 || value->shape(0) != size) {
        throw std::invalid_argument(std::string(name) + " must have shape (" +
                                    std::to_string(size) + ",)");
    }
    auto set = std::make_unique<Set>(size);
    const int* status = value->data();
    for (int_t i = 0; i < size; ++i) {
        const qpOASES::SubjectToStatus st = status[i] > 0   ? qpOASES::ST_UPPER
                                            : status[i] < 0 ? qpOASES::ST_LOWER
                                                            : qpOASES::ST_INACTIVE;
        if constexpr (std::is_same_v<Set, qpOASES::Bounds>) {
            set->setupBound(i, st);
        } else {
            set->setupConstraint(i, st);
        }
    }
    return set;
}

class Solver {
   public:
    Solver(int nV, int nC, const qpOASES::Options& options, bool use_qproblemb)
        : nV_(nV), nC_(nC), bounds_only_(nC == 0 && use_qproblemb), options_(options) {
        if (nV <= 0 || nC < 0) {
            throw std::invalid_argument("qpOASES needs nV > 0 variables and nC >= 0 constraints");
        }
        options_.printLevel = qpOASES::PL_NONE;
    }

    int n_variables() const { return nV_; }
    int n_constraints() const { return nC_; }
    bool bounds_only() const { return bounds_only_; }
    bool initialised() const { return problem_ != nullptr; }

    Result init(const Array& H, const Array& g, const std::optional<Array>& A,
                const std::optional<Array>& lb, const std::optional<Array>& ub,
                const std::optional<Array>& lbA, const std::optional<Array>& ubA, int max_wsr,
                std::optional<double> max_cpu_time, const std::optional<Array>& x0,
                const std::optional<Array>& y0, const std::optional<Status>& bounds,
                const std::optional<Status>& constraints) {
        check_matrix(H, nV_, nV_, "H");
        H_.assign(H.data(), H.data() + H.size());
        if (nC_ > 0) {
            if (!A) throw std::invalid_argument("A is required when nC > 0");
            check_matrix(*A, nC_, nV_, "A");
            A_.assign(A->data(), A->data() + A->size());
        }
        const double* pg = data_or_null(g, nV_, "g");
        const double* plb = data_or_null(lb, nV_, "lb");
        const double* pub = data_or_null(ub, nV_, "ub");
        const double* plbA = data_or_null(lbA, nC_, "lbA");
        const double* pubA = data_or_null(ubA, nC_, "ubA");
        const double* px0 = data_or_null(x0, nV_, "x0");
        const double* py0 = data_or_null(y0, nV_ + nC_, "y0");
        auto guess_b = guessed_set<qpOASES::Bounds>(bounds, nV_, "bounds");
        auto guess_c = guessed_set<qpOASES::Constraints>(constraints, nC_, "constraints");
        int_t nwsr = max_wsr;
        real_t cpu = max_cpu_time.value_or(qpOASES::INFTY);
        const qpOASES::HessianType type = hessian_type(H_, nV_);
        qpOASES::returnValue ret;
        {
            py::gil_scoped_release release;
            if (bounds_only()) {
                auto problem = std::make_unique<qpOASES::QProblemB>(nV_, type);
                problem->setOptions(options_);
                silence();
                ret = problem->init(H_.data(), pg, plb, pub, nwsr, &cpu, px0, py0, guess_b.get());
                problem_ = std::move(problem);
            } else {
                auto problem = std::make_unique<qpOASES::QProblem>(nV_, nC_, type);
                problem->setOptions(options_);
                silence();
                ret = problem->init(H_.data(), pg, A_.data(), plb, pub, plbA, pubA, nwsr, &cpu,
                                    px0, py0, guess_b.get(), guess_c.get());
                problem_ = std::move(problem);
            }
        }
        return collect(ret, nwsr, cpu);
    }

    Result hotstart(const Array& g, const std::optional<Array>& lb, const std::optional<Array>& ub,
                    const std::optional<Array>& lbA, const std::optional<Array>& ubA, int max_wsr,
                    std::optional<double> max_cpu_time) {
        if (!problem_) {
            throw std::runtime_error("hotstart needs a previous init() of this Solver");
        }
        const double* pg = data_or_null(g, nV_, "g");
        const double* plb = data_or_null(lb, nV_, "lb");
        const double* pub = data_or_null(ub, nV_, "ub");
        const double* plbA = data_or_null(lbA, nC_, "lbA");
        const double* pubA = data_or_null(ubA, nC_, "ubA");
        int_t nwsr = max_wsr;
        real_t cpu = max_cpu_time.value_or(qpOASES::INFTY);
        qpOASES::returnValue ret;
        {
            py::gil_scoped_release release;
            silence();
            if (bounds_only()) {
                ret = problem_->hotstart(pg, plb, pub, nwsr, &cpu);
            } else {
                auto* problem = static_cast<qpOASES::QProblem*>(problem_.get());
                ret = problem->hotstart(pg, plb, pub, plbA, pubA, nwsr, &cpu);
            }
        }
        return collect(ret, nwsr, cpu);
    }

   private:
    Result collect(qpOASES::returnValue ret, int_t nwsr, real_t cpu) {
        Result result;
        const int n_dual = nV_ + nC_;
        result.x = py::array_t<double>(nV_);
        result.y = py::array_t<double>(n_dual);
        result.working_set = py::array_t<double>(n_dual);
        double* x = result.x.mutable_data();
        double* y = result.y.mutable_data();
        double* ws = result.working_set.mutable_data();
        const double nan = std::numeric_limits<double>::quiet_NaN();
        if (problem_->getPrimalSolution(x) != qpOASES::SUCCESSFUL_RETURN) {
            std::fill(x, x + nV_, nan);
        }
        if (problem_->getDualSolution(y) != qpOASES::SUCCESSFUL_RETURN) {
            std::fill(y, y + n_dual, nan);
        }
        if (problem_->getWorkingSet(ws) != qpOASES::SUCCESSFUL_RETURN) {
            std::fill(ws, ws + n_dual, 0.0);
        }
        result.return_value = static_cast<int>(ret);
        result.message = qpOASES::MessageHandling::getErrorCodeMessage(ret);
        result.nwsr = static_cast<int>(nwsr);
        result.cpu_time = cpu;
        result.solved = problem_->getStatus() == qpOASES::QPS_SOLVED;
        if (result.solved) result.objective = problem_->getObjVal();
        result.infeasible = problem_->isInfeasible() == qpOASES::BT_TRUE;
        result.unbounded = problem_->isUnbounded() == qpOASES::BT_TRUE;
        result.regularised = problem_->usingRegularisation() == qpOASES::BT_TRUE;
        return result;
    }

    int nV_;
    int nC_;
    bool bounds_only_;  // QProblemB instead of QProblem
    qpOASES::Options options_;
    std::vector<double> H_;  // owned copies: qpOASES keeps shallow pointers to H and A
    std::vector<double> A_;
    std::unique_ptr<qpOASES::QProblemB> problem_;  // a QProblem unless bounds_only_
};

qpOASES::Options preset(const std::string& name) {
    qpOASES::Options options;
    if (name == "default") {
        options.setToDefault();
    } else if (name == "reliable") {
        options.setToReliable();
    } else if (name == "mpc") {
        options.setToMPC();
    } else if (name == "fast") {
        options.setToFast();
    } else {
        throw std::invalid_argument("unknown qpOASES preset '" + name +
                                    "'; choose default, reliable, mpc or fast");
    }
    options.printLevel = qpOASES::PL_NONE;
    return options;
}

}  // namespace

#define TMPC_BOOL_OPTION(field)                                                              \
    def_property(                                                                            \
        #field, [](const qpOASES::Options& o) { return o.field == qpOASES::BT_TRUE; },       \
        [](qpOASES::Options& o, bool v) { o.field = v ? qpOASES::BT_TRUE : qpOASES::BT_FALSE; })
#define TMPC_OPTION(field) def_readwrite(#field, &qpOASES::Options::field)
#define TMPC_RESULT(field) def_readonly(#field, &Result::field)

PYBIND11_MODULE(_qpoases, m) {
    m.doc() = "tmpc's binding of qpOASES 3.2 (cold, warm and hot-started QProblem/QProblemB)";
    m.attr("INFTY") = qpOASES::INFTY;
    m.attr("SUCCESSFUL_RETURN") = static_cast<int>(qpOASES::SUCCESSFUL_RETURN);
    m.attr("RET_MAX_NWSR_REACHED") = static_cast<int>(qpOASES::RET_MAX_NWSR_REACHED);
    m.attr("RET_INIT_FAILED_INFEASIBILITY") =
        static_cast<int>(qpOASES::RET_INIT_FAILED_INFEASIBILITY);
    m.attr("RET_INIT_FAILED_UNBOUNDEDNESS") =
        static_cast<int>(qpOASES::RET_INIT_FAILED_UNBOUNDEDNESS);
    m.attr("RET_HOTSTART_STOPPED_INFEASIBILITY") =
        static_cast<int>(qpOASES::RET_HOTSTART_STOPPED_INFEASIBILITY);
    m.attr("RET_HOTSTART_STOPPED_UNBOUNDEDNESS") =
        static_cast<int>(qpOASES::RET_HOTSTART_STOPPED_UNBOUNDEDNESS);
    m.def("message", [](int code) {
        return std::string(
            qpOASES::MessageHandling::getErrorCodeMessage(static_cast<qpOASES::returnValue>(code)));
    });

    py::class_<qpOASES::Options>(m, "Options", "qpOASES solver options (printing is always off)")
        .def(py::init(&preset), py::arg("preset") = "default",
             "Options of a preset: 'default', 'reliable', 'mpc' or 'fast'.")
        .TMPC_BOOL_OPTION(enableRamping)
        .TMPC_BOOL_OPTION(enableFarBounds)
        .TMPC_BOOL_OPTION(enableFlippingBounds)
        .TMPC_BOOL_OPTION(enableRegularisation)
        .TMPC_BOOL_OPTION(enableFullLITests)
        .TMPC_BOOL_OPTION(enableNZCTests)
        .TMPC_BOOL_OPTION(enableEqualities)
        .TMPC_BOOL_OPTION(enableInertiaCorrection)
        .TMPC_BOOL_OPTION(enableDropInfeasibles)
        .TMPC_OPTION(enableDriftCorrection)
        .TMPC_OPTION(enableCholeskyRefactorisation)
        .TMPC_OPTION(terminationTolerance)
        .TMPC_OPTION(boundTolerance)
        .TMPC_OPTION(boundRelaxation)
        .TMPC_OPTION(epsNum)
        .TMPC_OPTION(epsDen)
        .TMPC_OPTION(maxPrimalJump)
        .TMPC_OPTION(maxDualJump)
        .TMPC_OPTION(initialRamping)
        .TMPC_OPTION(finalRamping)
        .TMPC_OPTION(initialFarBounds)
        .TMPC_OPTION(growFarBounds)
        .TMPC_OPTION(epsFlipping)
        .TMPC_OPTION(numRegularisationSteps)
        .TMPC_OPTION(epsRegularisation)
        .TMPC_OPTION(numRefinementSteps)
        .TMPC_OPTION(epsIterRef)
        .TMPC_OPTION(epsLITests)
        .TMPC_OPTION(epsNZCTests)
        .TMPC_OPTION(rcondSMin)
        .def_property(
            "initialStatusBounds",
            [](const qpOASES::Options& o) { return static_cast<int>(o.initialStatusBounds); },
            [](qpOASES::Options& o, int v) {
                o.initialStatusBounds = v > 0   ? qpOASES::ST_UPPER
                                        : v < 0 ? qpOASES::ST_LOWER
                                                : qpOASES::ST_INACTIVE;
            });

    py::class_<Result>(m, "Result", "Outcome of one init/hotstart call")
        .TMPC_RESULT(x)
        .TMPC_RESULT(y)
        .TMPC_RESULT(working_set)
        .TMPC_RESULT(return_value)
        .TMPC_RESULT(message)
        .TMPC_RESULT(nwsr)
        .TMPC_RESULT(cpu_time)
        .TMPC_RESULT(objective)
        .TMPC_RESULT(solved)
        .TMPC_RESULT(infeasible)
        .TMPC_RESULT(unbounded)
        .TMPC_RESULT(regularised)
        .def("__repr__", [](const Result& r) {
            return "Result(return_value=" + std::to_string(r.return_value) + " '" + r.message +
                   "', nwsr=" + std::to_string(r.nwsr) + ", solved=" + (r.solved ? "True" : "False") +
                   ")";
        });

    py::class_<Solver>(m, "Solver", "A qpOASES QProblem, or QProblemB for bound-only problems")
        .def(py::init<int, int, const qpOASES::Options&, bool>(), py::arg("nV"), py::arg("nC"),
             py::arg("options"), py::arg("use_qproblemb") = true,
             "nV variables, nC general constraints; QProblemB when nC == 0 and use_qproblemb.")
        .def_property_readonly("n_variables", &Solver::n_variables)
        .def_property_readonly("n_constraints", &Solver::n_constraints)
        .def_property_readonly("bounds_only", &Solver::bounds_only)
        .def_property_readonly("initialised", &Solver::initialised)
        .def("init", &Solver::init, py::arg("H"), py::arg("g"), py::arg("A") = py::none(),
             py::arg("lb") = py::none(), py::arg("ub") = py::none(), py::arg("lbA") = py::none(),
             py::arg("ubA") = py::none(), py::arg("max_wsr") = 1000,
             py::arg("max_cpu_time") = py::none(), py::arg("x0") = py::none(),
             py::arg("y0") = py::none(), py::arg("bounds") = py::none(),
             py::arg("constraints") = py::none(),
             "Solve from scratch (QProblem::init), optionally from a guessed working set "
             "(bounds, constraints: -1 lower, +1 upper, 0 inactive) and a primal/dual start.")
        .def("hotstart", &Solver::hotstart, py::arg("g"), py::arg("lb") = py::none(),
             py::arg("ub") = py::none(), py::arg("lbA") = py::none(), py::arg("ubA") = py::none(),
             py::arg("max_wsr") = 1000, py::arg("max_cpu_time") = py::none(),
             "Solve for new vectors with the same H and A from the previous working set "
             "(QProblem::hotstart).");
}
