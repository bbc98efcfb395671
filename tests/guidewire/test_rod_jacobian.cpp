// Analytic gradient and Hessian of the discrete elastic rod energy vs central finite
// differences of the energy (VERIFICATION.md A, "Jacobians": 1e-6 relative), on random
// configurations with rest curvature and twist. The force is f = −∂E/∂q and the
// stiffness ∂f/∂q = −∂²E/∂q²; finite differences move q and parallel-transport the
// reference frames from the configuration under test (exactly what the step does).
#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "engine/guidewire/rod.h"

using namespace endo::guidewire;

namespace {

RodModel random_model(int N, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0.5, 1.5);
  RodModel m;
  m.n_nodes = N;
  m.dt = 1e-3;
  m.arclength.resize(N);
  m.arclength[0] = 0.0;
  for (int e = 0; e < N - 1; ++e) {
    m.rest_length.push_back(u(rng));
    m.arclength[e + 1] = m.arclength[e] + m.rest_length.back();
    m.EA.push_back(2.0 * u(rng));
    m.EI.push_back(u(rng));
    m.GJ.push_back(0.7 * u(rng));
    m.radius.push_back(0.01);
    m.inertia.push_back(1e-3);
  }
  m.mass.assign(N, 1.0);
  std::normal_distribution<double> g(0.0, 0.4);
  m.kappa_bar.assign(N, Eigen::Vector2d::Zero());
  for (int i = 1; i + 1 < N; ++i) m.kappa_bar[i] = Eigen::Vector2d(g(rng), g(rng));
  return m;
}

// Random bent, stretched and twisted configuration reached from the straight one by
// a smooth path of parallel-transported frames.
void randomise(const RodModel& m, RodState& s, std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  const int substeps = 20;
  std::vector<Vec3> target(s.x.size());
  Vec3 dir = Vec3::UnitX(), p = Vec3::Zero();
  target[0] = p;
  for (size_t e = 0; e + 1 < s.x.size(); ++e) {
    dir = (dir + 0.6 * Vec3(g(rng), g(rng), g(rng))).normalized();
    p += m.rest_length[e] * (1.0 + 0.1 * g(rng)) * dir;
    target[e + 1] = p;
  }
  const std::vector<Vec3> start = s.x;
  for (int k = 1; k <= substeps; ++k) {
    const double a = static_cast<double>(k) / substeps;
    for (size_t i = 0; i < s.x.size(); ++i) s.x[i] = (1 - a) * start[i] + a * target[i];
    rod_update_frames(m, s);
  }
  for (double& th : s.theta) th = 0.8 * g(rng);
}

// Energy after moving dof a by da and dof b by db (frames transported from s).
double energy_at(const RodModel& m, const RodState& s, RodState& tmp, int a, double da, int b, double db) {
  tmp = s;
  auto move = [&](int dof, double d) {
    if (dof < 0 || d == 0.0) return;
    if (dof % 4 == 3) tmp.theta[dof / 4] += d;
    else tmp.x[dof / 4](dof % 4) += d;
  };
  move(a, da);
  move(b, db);
  rod_update_frames(m, tmp);
  return rod_energy(m, tmp).total();
}

}  // namespace

TEST(RodJacobian, GradientAndHessianMatchFiniteDifferences) {
  std::mt19937 rng(12345);
  for (int trial = 0; trial < 6; ++trial) {
    const int N = 5 + trial % 3;
    const RodModel m = random_model(N, rng);
    RodState s = make_rod_state(m, {m.length(), 0.0});
    randomise(m, s, rng);
    RodState tmp = make_rod_state(m, {m.length(), 0.0});
    const int n = m.n_dofs();
    std::vector<double> grad(static_cast<size_t>(n));
    rod_gradient(m, s, grad);
    const Eigen::MatrixXd H = rod_hessian_dense(m, s);
    // symmetric by construction
    EXPECT_LE((H - H.transpose()).cwiseAbs().maxCoeff(), 1e-12 * H.cwiseAbs().maxCoeff());

    const double h = 1e-3;
    double gmax = 0.0, gerr = 0.0;
    for (int a = 0; a < n; ++a) {
      // Richardson-extrapolated central difference, O(h⁴)
      auto d1 = [&](double hh) {
        return (energy_at(m, s, tmp, a, hh, -1, 0) - energy_at(m, s, tmp, a, -hh, -1, 0)) / (2 * hh);
      };
      const double fd = (4.0 * d1(h / 2) - d1(h)) / 3.0;
      gmax = std::max(gmax, std::abs(grad[a]));
      gerr = std::max(gerr, std::abs(fd - grad[a]));
    }
    EXPECT_LE(gerr, 1e-6 * gmax) << "trial " << trial;

    double hmax = H.cwiseAbs().maxCoeff(), herr = 0.0;
    for (int a = 0; a < n; ++a)
      for (int b = a; b < n; ++b) {
        auto d2 = [&](double hh) {
          return (energy_at(m, s, tmp, a, hh, b, hh) - energy_at(m, s, tmp, a, hh, b, -hh) -
                  energy_at(m, s, tmp, a, -hh, b, hh) + energy_at(m, s, tmp, a, -hh, b, -hh)) /
                 (4 * hh * hh);
        };
        const double fd = (4.0 * d2(h / 2) - d2(h)) / 3.0;
        herr = std::max(herr, std::abs(fd - H(a, b)));
        if (std::abs(fd - H(a, b)) > 1e-6 * hmax)
          ADD_FAILURE() << "trial " << trial << " H(" << a << "," << b << ") = " << H(a, b) << " fd " << fd;
      }
    EXPECT_LE(herr, 1e-6 * hmax) << "trial " << trial;
  }
}
