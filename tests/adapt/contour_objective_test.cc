#include "mvpose/adapt/contour_objective.h"

#include <cmath>
#include <memory>
#include <numbers>
#include <random>
#include <set>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/sq/camera.h"
#include "mvpose/sq/raycaster.h"
#include "adapt_test_utils.h"
#include "test_utils.h"

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180;
using Vector17 = Eigen::Matrix<double, 17, 1>;

class ContourFixture : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    model_ = std::make_shared<const ContourModel>(sq::BodyShape::Generic());
  }
  static void TearDownTestSuite() { model_.reset(); }
  static std::shared_ptr<const ContourModel> model_;
};
std::shared_ptr<const ContourModel> ContourFixture::model_;

// ---------------------------------------------------------------------------
// DistanceMap

TEST(DistanceMap, BilinearLookupAndGradient) {
  std::mt19937 rng(testing::TestSeed());
  std::uniform_real_distribution<float> val(0.0f, 20.0f);
  const sq::Camera camera = sq::ReferenceRig()[0];
  DistanceMap m;
  m.camera = &camera;
  m.dt = cv::Mat1f(8, 10);
  for (int y = 0; y < 8; ++y) {
    for (int x = 0; x < 10; ++x) m.dt(y, x) = val(rng);
  }
  m.dt(3, 4) = 1e6f;  // above the truncation: clamped
  m.offset = cv::Point(30, 40);
  m.scale = 0.5;
  m.truncation = 25;
  auto cell = [&](int x, int y) -> double {
    if (x < 0 || y < 0 || x >= 10 || y >= 8) return 25.0;
    return std::min<double>(m.dt(y, x), 25.0);
  };
  std::uniform_real_distribution<double> px(2 * 30 - 6, 2 * (30 + 12));
  std::uniform_real_distribution<double> py(2 * 40 - 6, 2 * (40 + 10));
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector2d p(px(rng), py(rng));
    // Independent bilinear interpolation: index = 0.5 p - offset.
    const double ix = 0.5 * p.x() - 30, iy = 0.5 * p.y() - 40;
    const int x0 = static_cast<int>(std::floor(ix)), y0 = static_cast<int>(std::floor(iy));
    const double wx = ix - x0, wy = iy - y0;
    const double expected = cell(x0, y0) * (1 - wx) * (1 - wy) + cell(x0 + 1, y0) * wx * (1 - wy) +
                            cell(x0, y0 + 1) * (1 - wx) * wy + cell(x0 + 1, y0 + 1) * wx * wy;
    Eigen::Vector2d grad;
    EXPECT_NEAR(m.Lookup(p, &grad), expected, 1e-9);
    // Gradient against central differences, away from the cell borders.
    if (wx > 0.01 && wx < 0.99 && wy > 0.01 && wy < 0.99) {
      const double h = 1e-5;
      const double gx = (m.Lookup(p + Eigen::Vector2d(h, 0)) - m.Lookup(p - Eigen::Vector2d(h, 0))) / (2 * h);
      const double gy = (m.Lookup(p + Eigen::Vector2d(0, h)) - m.Lookup(p - Eigen::Vector2d(0, h))) / (2 * h);
      EXPECT_NEAR(grad.x(), gx, 1e-6);
      EXPECT_NEAR(grad.y(), gy, 1e-6);
    }
  }
  // Far outside: the truncation, zero gradient.
  Eigen::Vector2d grad;
  EXPECT_EQ(m.Lookup(Eigen::Vector2d(-1e9, 5), &grad), 25.0);
  EXPECT_TRUE(grad.isZero(0));
  EXPECT_EQ(m.Lookup(Eigen::Vector2d(std::nan(""), 5), &grad), 25.0);
  // A cell centre returns the cell value: index (2, 5) is pixel (64, 90).
  EXPECT_NEAR(m.Lookup(Eigen::Vector2d(64, 90)), cell(2, 5), 1e-12);
}

TEST(DistanceMap, MakeDistanceMapIsTheEuclideanDistanceToTheEdges) {
  const sq::Camera camera = sq::ReferenceRig()[1];
  cv::Mat1b edges(40, 50, std::uint8_t{0});
  edges(10, 12) = 255;
  edges(30, 40) = 1;
  const DistanceMap m = MakeDistanceMap(&camera, edges, cv::Point(100, 200), 2.0, 100.0f);
  ASSERT_EQ(m.dt.rows, 40);
  ASSERT_EQ(m.dt.cols, 50);
  for (int y = 0; y < 40; ++y) {
    for (int x = 0; x < 50; ++x) {
      const double d = std::min(std::hypot(x - 12.0, y - 10.0), std::hypot(x - 40.0, y - 30.0));
      // DIST_MASK_PRECISE is exact for L2.
      EXPECT_NEAR(m.dt(y, x), d, 1e-3) << x << "," << y;
    }
  }
  // Pixel p maps to 2 p - offset: the edge at index (12, 10) is pixel (56, 105).
  EXPECT_NEAR(m.Lookup(Eigen::Vector2d(56, 105)), 0.0, 1e-6);
  EXPECT_EQ(MakeDistanceMap(&camera, cv::Mat1b(5, 5, std::uint8_t{0}), {}, 1.0, 7.0f).dt(2, 2), 7.0f);
  EXPECT_THROW(MakeDistanceMap(nullptr, edges, {}, 1.0, 1.0f), std::invalid_argument);
  EXPECT_THROW(MakeDistanceMap(&camera, edges, {}, 0.0, 1.0f), std::invalid_argument);
  EXPECT_THROW(MakeDistanceMap(&camera, cv::Mat1f(3, 3), {}, 1.0, 1.0f), std::invalid_argument);
}

// ---------------------------------------------------------------------------
// ContourModel

TEST_F(ContourFixture, VertexCountsFollowTheSpacingAndChainsFollowTheKinematics) {
  ContourModelOptions coarse;
  coarse.vertex_spacing = 0.04;
  const ContourModel coarse_model(model_->shared_raycaster(), coarse);
  // Equal-distance sampling: ~ area / D^2, so halving D gives ~4x vertices.
  const double ratio = static_cast<double>(model_->NumVertices()) / coarse_model.NumVertices();
  EXPECT_GT(ratio, 3.0);
  EXPECT_LT(ratio, 4.5);
  EXPECT_EQ(model_->num_parts(), 9);
  // The upper body (~1.3 m^2 of surface) at 2 cm: a few thousand vertices.
  EXPECT_GT(model_->NumVertices(), 1500);
  EXPECT_LT(model_->NumVertices(), 6000);

  auto chain = [&](sq::Part p) { return model_->ChainDofs(p); };
  for (int d = pi::kTorsoPhi; d <= pi::kTorsoPsi; ++d) {
    for (int p = 0; p < sq::kNumFullBodyParts; ++p) EXPECT_TRUE(chain(static_cast<sq::Part>(p)).test(d));
  }
  EXPECT_EQ(chain(sq::Part::kTorso).count(), 3u);
  EXPECT_EQ(chain(sq::Part::kNeck).count(), 3u);
  EXPECT_TRUE(chain(sq::Part::kHead).test(pi::kHeadPhi));
  EXPECT_TRUE(chain(sq::Part::kHead).test(pi::kHeadPsi));
  const auto lower_arm = chain(sq::Part::kLeftLowerArm);
  EXPECT_TRUE(lower_arm.test(pi::kLeftShoulderPhi) && lower_arm.test(pi::kLeftShoulderTheta) &&
              lower_arm.test(pi::kLeftShoulderPsi) && lower_arm.test(pi::kLeftElbow));
  EXPECT_FALSE(lower_arm.test(pi::kRightElbow) || lower_arm.test(pi::kHeadPhi));
  EXPECT_EQ(lower_arm.count(), 7u);
  EXPECT_FALSE(chain(sq::Part::kRightUpperArm).test(pi::kRightElbow));
  EXPECT_TRUE(chain(sq::Part::kRightHand).test(pi::kRightElbow));
}

// ---------------------------------------------------------------------------
// Rim vertices

TEST_F(ContourFixture, RimOfTheTruePoseLiesOnTheRayCastOutline) {
  const sq::UpperBodyPose pose = testing::TestPose();
  const testing::SyntheticViews views = testing::MakeViews(model_->raycaster(), pose, 40.0f);
  ContourObjective objective(model_);
  const RimSet rim = objective.FindRim(pose, views.maps);
  ASSERT_EQ(rim.per_view.size(), 3u);
  for (int c = 0; c < 3; ++c) {
    const std::vector<Eigen::Vector3d> points = objective.RimPoints(pose, rim, c);
    ASSERT_GT(points.size(), 100u) << c;
    // The outline pixels are the silhouette's boundary pixels, ~0.5 px
    // inside the true contour; a rim vertex is off the true contour by at
    // most its half spacing along the surface (~1 cm, ~1 px here), so most
    // lie within 1.5 px. Rim vertices inside the silhouette (a visible rim
    // in front of another part, e.g. where the arms meet the torso) are the
    // exception.
    int near = 0;
    for (const Eigen::Vector3d& X : points) {
      if (views.maps[c].Lookup(views.cameras[c].Project(X)) < 1.5) ++near;
    }
    EXPECT_GT(static_cast<double>(near) / points.size(), 0.85) << "view " << c;
  }
  const double e_true = objective.Evaluate(pose, views.maps, rim);
  EXPECT_LT(e_true, 1.5);
  std::cout << "[ info     ] E_s(true pose) = " << e_true << " px, rim vertices per view: "
            << rim.per_view[0].size() << " " << rim.per_view[1].size() << " " << rim.per_view[2].size()
            << ", model vertices " << model_->NumVertices() << "\n";
}

// Independent occlusion test with the inside-outside function (Q2), as the
// method does it: is some point of the segment from the camera centre to X,
// short of its last `tolerance` metres, inside a part other than X's own?
// (A grazing ray may dip under X's own part's true surface just before X when
// X is a sampled rim vertex rather than the exact contour; the inscribed
// ray-casting mesh does not, for the convex parts.)
bool HiddenByInsideOutside(const sq::BodyShape& shape, const sq::PosedBody& body,
                           const Eigen::Vector3d& C, const Eigen::Vector3d& X, double tolerance,
                           int own_part) {
  const Eigen::Vector3d d = (X - C).normalized();
  const double length = (X - C).norm() - tolerance;
  for (int p = 0; p < body.num_parts; ++p) {
    if (p == own_part) continue;
    const sq::SuperquadricParams& s = shape.OfPart(static_cast<sq::Part>(p));
    const Eigen::Isometry3d primitive_from_world = body.world_from_primitive[p].inverse();
    const double reach = 1.5 * std::max({s.a1, s.a2, s.a3});
    // Only the stretch of the segment near the part.
    const double t_centre = d.dot(body.world_from_primitive[p].translation() - C);
    const double t0 = std::max(0.0, t_centre - reach), t1 = std::min(length, t_centre + reach);
    for (double t = t0; t < t1; t += 0.0005) {
      if (sq::InsideOutside(s, primitive_from_world * (C + t * d)) < 1.0) return true;
    }
  }
  return false;
}

TEST_F(ContourFixture, HiddenRimVerticesAreDropped) {
  // Left forearm across the front of the torso: in the frontal cameras it
  // hides part of the torso's rim and vice versa.
  sq::UpperBodyPose pose = testing::TestPose();
  pose[pi::kLeftShoulderPhi] = 80 * kDeg;
  pose[pi::kLeftShoulderTheta] = 40 * kDeg;
  pose[pi::kLeftElbow] = 100 * kDeg;
  const testing::SyntheticViews views = testing::MakeViews(model_->raycaster(), pose, 40.0f);
  ContourModelOptions see_through = model_->options();
  see_through.visibility_tolerance = 1e4;  // every segment shortened to nothing
  ContourObjective all(std::make_shared<const ContourModel>(model_->shared_raycaster(), see_through));
  ContourObjective visible(model_);
  const RimSet rim_all = all.FindRim(pose, views.maps);
  const RimSet rim_visible = visible.FindRim(pose, views.maps);
  const sq::PosedBody body = sq::PoseBody(model_->shape(), pose);
  const double tol = model_->options().visibility_tolerance;
  int hidden_total = 0;
  for (int c = 0; c < 3; ++c) {
    const sq::Camera& camera = views.cameras[c];
    std::set<std::pair<int, int>> vis;
    for (const RimVertex& v : rim_visible.per_view[c]) vis.insert({v.part, v.index});
    const std::vector<Eigen::Vector3d> points = all.RimPoints(pose, rim_all, c);
    int agree = 0, hidden = 0;
    for (std::size_t k = 0; k < points.size(); ++k) {
      const RimVertex& v = rim_all.per_view[c][k];
      const Eigen::Vector3d& X = points[k];
      const bool is_visible = vis.count({v.part, v.index}) > 0;
      if (!is_visible) ++hidden;
      if (is_visible != HiddenByInsideOutside(model_->shape(), body, camera.center(), X, tol, v.part)) {
        ++agree;
      }
    }
    hidden_total += hidden;
    // The ray-cast meshes are inscribed polyhedra (<= 0.3 mm inside the
    // surface), so the two tests may disagree only for rays that graze a
    // surface within a fraction of a millimetre.
    EXPECT_GT(static_cast<double>(agree) / points.size(), 0.97) << "view " << c;
  }
  EXPECT_GT(hidden_total, 30);
}

TEST_F(ContourFixture, StochasticSubsetIsAThirdOfTheRim) {
  const sq::UpperBodyPose pose = testing::TestPose();
  const testing::SyntheticViews views = testing::MakeViews(model_->raycaster(), pose, 40.0f);
  ContourModelOptions see_through = model_->options();
  see_through.visibility_tolerance = 1e4;  // no visibility culling: exact counts
  ContourObjective objective(std::make_shared<const ContourModel>(model_->shared_raycaster(), see_through));
  const RimSet full = objective.FindRim(pose, views.maps);
  std::mt19937 rng(testing::TestSeed());
  const RimSet a = objective.FindRim(pose, views.maps, &rng);
  const RimSet b = objective.FindRim(pose, views.maps, &rng);
  bool differ = false;
  for (int c = 0; c < 3; ++c) {
    const std::size_t n = full.per_view[c].size();
    EXPECT_EQ(a.per_view[c].size(), (n + 2) / 3);
    std::set<std::pair<int, int>> all;
    for (const RimVertex& v : full.per_view[c]) all.insert({v.part, v.index});
    std::set<std::pair<int, int>> sa;
    for (const RimVertex& v : a.per_view[c]) {
      EXPECT_TRUE(all.count({v.part, v.index}));
      sa.insert({v.part, v.index});
    }
    EXPECT_EQ(sa.size(), a.per_view[c].size());  // no duplicates
    for (std::size_t k = 0; k < b.per_view[c].size(); ++k) {
      if (b.per_view[c][k].index != a.per_view[c][k].index) differ = true;
    }
  }
  EXPECT_TRUE(differ);  // resampled
}

// ---------------------------------------------------------------------------
// Gradient

TEST_F(ContourFixture, GradientMatchesCentralDifferencesWithTheRimFrozen) {
  const sq::UpperBodyPose truth = testing::TestPose();
  const testing::SyntheticViews views = testing::MakeViews(model_->raycaster(), truth, 40.0f);
  ContourObjective objective(model_);
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> n01;
  for (int trial = 0; trial < 4; ++trial) {
    // Off the truth, so that most rim vertices sit on DT slopes.
    sq::UpperBodyPose pose = truth;
    for (int i = 0; i < 3; ++i) pose[i] += 0.03 * n01(rng);
    for (int i = 3; i < 17; ++i) pose[i] += 5 * kDeg * n01(rng);
    std::mt19937 subset_rng(trial);
    const RimSet rim = objective.FindRim(pose, views.maps, trial % 2 ? &subset_rng : nullptr);
    Vector17 g;
    const double e = objective.Evaluate(pose, views.maps, rim, &g);
    EXPECT_GT(e, 1.0);
    auto f = [&](const Eigen::VectorXd& x) {
      Eigen::VectorXd out(1);
      out[0] = objective.Evaluate(sq::UpperBodyPose(Vector17(x)), views.maps, rim);
      return out;
    };
    // Small h: the bilinear DT has kinks at cell borders; with h = 1e-7 a
    // vertex moves ~1e-5 px, so few cross one.
    const Eigen::VectorXd numeric = testing::NumericJacobian(f, pose.vector(), 1e-7).transpose();
    const double scale = numeric.cwiseAbs().maxCoeff();
    EXPECT_GT(scale, 3.0);  // px per m or rad: a real slope
    EXPECT_THAT(Eigen::VectorXd(g), testing::EigenNear(numeric, 1e-4 * scale)) << "trial " << trial;
  }
}

TEST_F(ContourFixture, TruePoseIsAMinimumAlongEveryParameter) {
  // E_s grows when any single parameter moves off the truth (3 cm / 6 deg).
  const sq::UpperBodyPose truth = testing::TestPose();
  const testing::SyntheticViews views = testing::MakeViews(model_->raycaster(), truth, 40.0f);
  ContourObjective objective(model_);
  const double e0 = objective.Evaluate(truth, views.maps);
  // The head angles are left out: psi_h turns the near-spheroidal head
  // about its own axis, and the nod moves it by ~1 px only.
  double mean_increase = 0;
  int count = 0;
  for (int i = 0; i < 17; ++i) {
    if (i == pi::kHeadPhi || i == pi::kHeadTheta || i == pi::kHeadPsi) continue;
    for (double sign : {-1.0, 1.0}) {
      sq::UpperBodyPose p = truth;
      p[i] += sign * (i < 3 ? 0.03 : 6 * kDeg);
      const double e = objective.Evaluate(p, views.maps);
      EXPECT_GT(e, e0) << "parameter " << i << " sign " << sign;
      mean_increase += e - e0;
      ++count;
    }
  }
  EXPECT_GT(mean_increase / count, 0.5);
}

TEST_F(ContourFixture, BadInputThrows) {
  ContourObjective objective(model_);
  const testing::SyntheticViews views = testing::MakeViews(model_->raycaster(), testing::TestPose(), 40.0f);
  std::vector<DistanceMap> bad = views.maps;
  bad[1].camera = nullptr;
  EXPECT_THROW(objective.FindRim(testing::TestPose(), bad), std::invalid_argument);
  EXPECT_THROW(objective.FindRim(testing::TestPose(), views.maps, nullptr, 0.0), std::invalid_argument);
  const RimSet rim = objective.FindRim(testing::TestPose(), views.maps);
  EXPECT_THROW(objective.Evaluate(testing::TestPose(), std::span(views.maps).first(2), rim), std::invalid_argument);
  EXPECT_THROW(objective.FindRim(sq::FullBodyPose(), views.maps), std::invalid_argument);
  sq::UpperBodyPose nan_pose = testing::TestPose();
  nan_pose[4] = std::nan("");
  EXPECT_THROW(objective.FindRim(nan_pose, views.maps), std::invalid_argument);
  EXPECT_THROW(ContourObjective(nullptr), std::invalid_argument);
  ContourModelOptions o;
  o.vertex_spacing = 0;
  EXPECT_THROW(ContourModel(sq::BodyShape::Generic(), o), std::invalid_argument);
}

TEST(ContourObjectiveFullBody, FullBodyModelEvaluatesLegsToo) {
  ContourModelOptions o;
  o.full_body = true;
  o.vertex_spacing = 0.04;
  auto model = std::make_shared<const ContourModel>(sq::BodyShape::Generic(), o);
  EXPECT_EQ(model->num_parts(), 15);
  ContourObjective objective(model);
  sq::FullBodyPose pose = testing::TestPose().ToFullBody();
  pose[pi::kLeftKnee] = 0.5;
  const std::vector<sq::Camera> cameras = sq::ReferenceRig();
  std::vector<DistanceMap> maps;
  for (const auto& cam : cameras) {
    cv::Mat1f dt(cam.height(), cam.width());
    for (int y = 0; y < dt.rows; ++y) {
      for (int x = 0; x < dt.cols; ++x) dt(y, x) = static_cast<float>(0.05 * x + 0.02 * y);
    }
    maps.push_back({&cam, dt, {0, 0}, 1.0, 1e6f});
  }
  const RimSet rim = objective.FindRim(pose, maps);
  bool has_leg = false;
  for (const RimVertex& v : rim.per_view[0]) has_leg |= v.part >= sq::kNumUpperBodyParts;
  EXPECT_TRUE(has_leg);
  Eigen::Matrix<double, 25, 1> g;
  objective.Evaluate(pose, maps, rim, &g);
  auto f = [&](const Eigen::VectorXd& x) {
    Eigen::VectorXd out(1);
    out[0] = objective.Evaluate(sq::FullBodyPose(Eigen::Matrix<double, 25, 1>(x)), maps, rim);
    return out;
  };
  const Eigen::VectorXd numeric = testing::NumericJacobian(f, pose.vector(), 1e-6).transpose();
  // A linear ramp: bilinear interpolation is exact and smooth.
  EXPECT_THAT(Eigen::VectorXd(g), testing::EigenNear(numeric, 1e-5 * numeric.cwiseAbs().maxCoeff()));
  EXPECT_NE(g[pi::kLeftKnee], 0.0);
}

}  // namespace
}  // namespace mvpose::adapt
