// Volume carving into a ground-aligned voxel grid, connected voxel blobs
// with the method's criteria, and re-projection of voxels into the views
// (method/mvpose.md §1 steps 2-5).
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>

#include "mvpose/preprocess.h"

namespace mvpose {

namespace {

std::string Vec3Text(const Eigen::Vector3d& v) {
  std::string s = "(";
  s += std::to_string(v.x());
  s += ", ";
  s += std::to_string(v.y());
  s += ", ";
  s += std::to_string(v.z());
  s += ")";
  return s;
}

// Projection of camera coordinates to pixels, with distortion, refusing
// points behind the camera or so far outside the view that the distortion
// polynomial could fold them back into the image.
struct FastProjector {
  Eigen::Matrix3d K;
  sq::Distortion distortion;
  bool distorted = false;
  double max_r2 = std::numeric_limits<double>::infinity();

  explicit FastProjector(const sq::Camera& camera)
      : K(camera.K()), distortion(camera.distortion()), distorted(!camera.distortion().IsZero()) {
    if (distorted) {
      double r2 = 0;
      const double w = camera.width() - 0.5, h = camera.height() - 0.5;
      for (const Eigen::Vector2d& c : {Eigen::Vector2d(-0.5, -0.5), Eigen::Vector2d(w, -0.5),
                                       Eigen::Vector2d(-0.5, h), Eigen::Vector2d(w, h)})
        r2 = std::max(r2, camera.PixelToNormalized(c).squaredNorm());
      max_r2 = 2.0 * r2;
    }
  }

  bool operator()(const Eigen::Vector3d& xc, Eigen::Vector2d* pixel) const {
    if (!(xc.z() > 1e-9)) return false;
    Eigen::Vector2d xn(xc.x() / xc.z(), xc.y() / xc.z());
    if (distorted) {
      if (xn.squaredNorm() > max_r2) return false;
      xn = sq::DistortNormalized(distortion, xn);
    }
    *pixel = Eigen::Vector2d(K(0, 0) * xn.x() + K(0, 1) * xn.y() + K(0, 2), K(1, 1) * xn.y() + K(1, 2));
    return true;
  }
};

// Convex hull (counter-clockwise in image coordinates) of up to 8 points,
// Andrew's monotone chain; returns the number of hull points written.
int ConvexHull8(std::array<cv::Point, 8> p, int n, cv::Point* hull) {
  std::sort(p.begin(), p.begin() + n,
            [](const cv::Point& a, const cv::Point& b) { return a.x < b.x || (a.x == b.x && a.y < b.y); });
  auto cross = [](const cv::Point& o, const cv::Point& a, const cv::Point& b) {
    return static_cast<std::int64_t>(a.x - o.x) * (b.y - o.y) -
           static_cast<std::int64_t>(a.y - o.y) * (b.x - o.x);
  };
  int k = 0;
  for (int i = 0; i < n; ++i) {
    while (k >= 2 && cross(hull[k - 2], hull[k - 1], p[i]) <= 0) --k;
    hull[k++] = p[i];
  }
  for (int i = n - 2, t = k + 1; i >= 0; --i) {
    while (k >= t && cross(hull[k - 2], hull[k - 1], p[i]) <= 0) --k;
    hull[k++] = p[i];
  }
  return std::max(1, k - 1);
}

}  // namespace

// ---------------------------------------------------------------------------

bool GridOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = "grid options: " + m;
    return false;
  };
  if (!(size.allFinite() && (size.array() > 0).all()))
    return fail("size " + Vec3Text(size) + ": expected three positive lengths (m)");
  if (!(cells.array() > 0).all()) return fail("cells: expected three positive counts");
  if (static_cast<double>(cells.x()) * cells.y() * cells.z() > 2e8)
    return fail("cells: more than 2e8 voxels");
  if (centre && !centre->allFinite()) return fail("centre must be finite");
  return true;
}

bool CarvingOptions::IsValid(std::string* why) const {
  if (!grid.IsValid(why)) return false;
  if (min_views < 0) {
    if (why) *why = "carving options: min_views = " + std::to_string(min_views) + ": expected >= 0";
    return false;
  }
  return true;
}

bool BlobOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = "blob options: " + m;
    return false;
  };
  if (min_voxels < 1) return fail("min_voxels = " + std::to_string(min_voxels) + ": expected >= 1");
  if (!(max_ground_gap >= 0)) return fail("max_ground_gap must be >= 0 (m)");
  if (!(min_mass >= 0 && min_mass <= 1)) return fail("min_mass must lie in [0, 1]");
  if (!std::isfinite(torso_cut_height)) return fail("torso_cut_height must be finite (m)");
  return true;
}

Eigen::Vector2d CamerasFootprintCentre(const std::vector<sq::Camera>& cameras) {
  if (cameras.empty()) throw std::invalid_argument("CamerasFootprintCentre: no cameras");
  // Least-squares point closest to the optical axes:
  // sum_i (I - d_i d_i^T) (M - C_i) = 0.
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const sq::Camera& c : cameras) {
    const Eigen::Vector3d d = c.OpticalAxis().normalized();
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - d * d.transpose();
    A += P;
    b += P * c.center();
    mean += c.center().head<2>();
  }
  mean /= static_cast<double>(cameras.size());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(A);
  // With (nearly) parallel axes A is singular along the common direction.
  if (cameras.size() < 2 || eig.eigenvalues()(0) < 1e-3 * eig.eigenvalues()(2)) return mean;
  return A.ldlt().solve(b).head<2>();
}

VoxelGrid::VoxelGrid(const Eigen::Vector3d& origin, const Eigen::Vector3d& size, const Eigen::Vector3i& cells)
    : origin_(origin), cells_(cells) {
  if (!origin.allFinite() || !size.allFinite() || !(size.array() > 0).all() || !(cells.array() > 0).all())
    throw std::invalid_argument("VoxelGrid: origin " + Vec3Text(origin) + ", size " + Vec3Text(size) +
                                ": expected finite values, positive sizes and cell counts");
  voxel_size_ = size.cwiseQuotient(cells.cast<double>());
}

VoxelGrid VoxelGrid::FromOptions(const GridOptions& options, const std::vector<sq::Camera>& cameras) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("VoxelGrid: " + why);
  const Eigen::Vector2d centre = options.centre ? *options.centre : CamerasFootprintCentre(cameras);
  const Eigen::Vector3d origin(centre.x() - 0.5 * options.size.x(), centre.y() - 0.5 * options.size.y(), 0.0);
  return VoxelGrid(origin, options.size, options.cells);
}

Eigen::Vector3i VoxelGrid::Cell(int index) const {
  const int iz = index % cells_.z();
  const int rest = index / cells_.z();
  return Eigen::Vector3i(rest / cells_.y(), rest % cells_.y(), iz);
}

Eigen::Vector3d VoxelGrid::Centre(int ix, int iy, int iz) const {
  return origin_ + (Eigen::Vector3d(ix, iy, iz).array() + 0.5).matrix().cwiseProduct(voxel_size_);
}

Eigen::Vector3d VoxelGrid::Centre(int index) const {
  const Eigen::Vector3i c = Cell(index);
  return Centre(c.x(), c.y(), c.z());
}

// ---------------------------------------------------------------------------

VolumeCarver::VolumeCarver(std::vector<sq::Camera> cameras, const CarvingOptions& options)
    : cameras_(std::move(cameras)) {
  if (cameras_.size() < 2)
    throw std::invalid_argument("VolumeCarver: " + std::to_string(cameras_.size()) +
                                " cameras, expected at least 2");
  for (std::size_t v = 0; v < cameras_.size(); ++v) {
    std::string why;
    if (!cameras_[v].IsValid(&why))
      throw std::invalid_argument("VolumeCarver: camera " + std::to_string(v) + ": " + why);
  }
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("VolumeCarver: " + why);
  const int n = static_cast<int>(cameras_.size());
  if (options.min_views > n)
    throw std::invalid_argument("VolumeCarver: min_views = " + std::to_string(options.min_views) +
                                " exceeds the number of cameras (" + std::to_string(n) + ")");
  required_views_ = options.min_views == 0 ? n : options.min_views;
  grid_ = VoxelGrid::FromOptions(options.grid, cameras_);

  // The pixel of every voxel centre in every view, column by column: along
  // a column the camera coordinates are affine in iz.
  const Eigen::Vector3i cells = grid_.cells();
  pixel_.assign(n, std::vector<std::int32_t>(grid_.NumVoxels(), -1));
  for (int v = 0; v < n; ++v) {
    const sq::Camera& cam = cameras_[v];
    const FastProjector project(cam);
    const Eigen::Vector3d step = cam.R() * Eigen::Vector3d(0, 0, grid_.voxel_size().z());
    const int w = cam.width(), h = cam.height();
    std::int32_t* table = pixel_[v].data();
    tbb::parallel_for(0, cells.x(), [&](int ix) {
      for (int iy = 0; iy < cells.y(); ++iy) {
        const Eigen::Vector3d xc0 = cam.WorldToCamera(grid_.Centre(ix, iy, 0));
        const int base = grid_.Index(ix, iy, 0);
        for (int iz = 0; iz < cells.z(); ++iz) {
          Eigen::Vector2d p;
          if (!project(xc0 + iz * step, &p)) continue;
          const double px = std::floor(p.x() + 0.5), py = std::floor(p.y() + 0.5);
          if (px < 0 || py < 0 || px >= w || py >= h) continue;
          table[base + iz] = static_cast<std::int32_t>(py) * w + static_cast<std::int32_t>(px);
        }
      }
    });
  }
}

void VolumeCarver::Carve(const std::vector<cv::Mat>& masks, std::vector<std::uint8_t>* occupancy) const {
  const int n = static_cast<int>(cameras_.size());
  if (static_cast<int>(masks.size()) != n)
    throw std::invalid_argument("VolumeCarver::Carve: " + std::to_string(masks.size()) +
                                " masks, expected one per camera (" + std::to_string(n) + ")");
  std::vector<cv::Mat> cont(n);
  std::vector<const std::uint8_t*> data(n);
  for (int v = 0; v < n; ++v) {
    const cv::Mat& m = masks[v];
    if (m.type() != CV_8UC1 || m.cols != cameras_[v].width() || m.rows != cameras_[v].height())
      throw std::invalid_argument("VolumeCarver::Carve: mask " + std::to_string(v) + " must be 8UC1 of " +
                                  std::to_string(cameras_[v].width()) + " x " +
                                  std::to_string(cameras_[v].height()) + " (camera " +
                                  cameras_[v].name() + "), got " + std::to_string(m.cols) + " x " +
                                  std::to_string(m.rows) + " with type " + std::to_string(m.type()));
    cont[v] = m.isContinuous() ? m : m.clone();
    data[v] = cont[v].ptr<std::uint8_t>();
  }
  occupancy->assign(grid_.NumVoxels(), 0);
  std::uint8_t* occ = occupancy->data();
  const int column = grid_.cells().y() * grid_.cells().z();
  const int need = required_views_;
  tbb::parallel_for(0, grid_.cells().x(), [&](int ix) {
    const int begin = ix * column, end = begin + column;
    for (int i = begin; i < end; ++i) {
      int hits = 0, misses = 0;
      for (int v = 0; v < n; ++v) {
        const std::int32_t p = pixel_[v][i];
        if (p >= 0 && data[v][p]) {
          if (++hits >= need) break;
        } else if (++misses > n - need) {
          break;
        }
      }
      occ[i] = hits >= need ? 1 : 0;
    }
  });
}

std::vector<std::uint8_t> VolumeCarver::Carve(const std::vector<cv::Mat>& masks) const {
  std::vector<std::uint8_t> occupancy;
  Carve(masks, &occupancy);
  return occupancy;
}

// ---------------------------------------------------------------------------

std::string BlobStats::ToString() const {
  return std::to_string(components) + " components: " + std::to_string(rejected_small) +
         " below the voxel minimum, " + std::to_string(rejected_ground) + " too far above the ground, " +
         std::to_string(rejected_mass) + " failing the mass criterion, " + std::to_string(accepted) + " accepted";
}

std::vector<VoxelComponent> FindBlobs(const VoxelGrid& grid, const std::vector<std::uint8_t>& occupancy,
                                      const BlobOptions& options, BlobStats* stats) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("FindBlobs: " + why);
  if (static_cast<int>(occupancy.size()) != grid.NumVoxels())
    throw std::invalid_argument("FindBlobs: occupancy has " + std::to_string(occupancy.size()) +
                                " entries, expected the grid's " + std::to_string(grid.NumVoxels()));
  BlobStats local;
  const Eigen::Vector3i c = grid.cells();
  std::vector<std::uint8_t> seen(occupancy.size(), 0);
  std::vector<int> column_mass(static_cast<std::size_t>(c.x()) * c.y(), 0);
  std::vector<VoxelComponent> result;
  std::vector<int> stack;
  for (int start = 0; start < grid.NumVoxels(); ++start) {
    if (!occupancy[start] || seen[start]) continue;
    VoxelComponent comp;
    seen[start] = 1;
    stack.assign(1, start);
    while (!stack.empty()) {
      const int i = stack.back();
      stack.pop_back();
      comp.voxels.push_back(i);
      const Eigen::Vector3i p = grid.Cell(i);
      for (int dx = -1; dx <= 1; ++dx) {
        const int x = p.x() + dx;
        if (x < 0 || x >= c.x()) continue;
        for (int dy = -1; dy <= 1; ++dy) {
          const int y = p.y() + dy;
          if (y < 0 || y >= c.y()) continue;
          for (int dz = -1; dz <= 1; ++dz) {
            const int z = p.z() + dz;
            if (z < 0 || z >= c.z()) continue;
            const int manhattan = std::abs(dx) + std::abs(dy) + std::abs(dz);
            if (manhattan == 0 || (!options.connectivity26 && manhattan > 1)) continue;
            const int j = grid.Index(x, y, z);
            if (occupancy[j] && !seen[j]) {
              seen[j] = 1;
              stack.push_back(j);
            }
          }
        }
      }
    }
    ++local.components;
    if (static_cast<int>(comp.voxels.size()) < options.min_voxels) {
      ++local.rejected_small;
      continue;
    }
    comp.min_iz = c.z();
    comp.max_iz = -1;
    for (int i : comp.voxels) {
      const int iz = i % c.z();
      comp.min_iz = std::min(comp.min_iz, iz);
      comp.max_iz = std::max(comp.max_iz, iz);
      comp.max_column_mass = std::max(comp.max_column_mass, ++column_mass[i / c.z()]);
    }
    for (int i : comp.voxels) column_mass[i / c.z()] = 0;
    const double bottom = grid.origin().z() + comp.min_iz * grid.voxel_size().z();
    if (bottom > options.max_ground_gap + 1e-12) {
      ++local.rejected_ground;
      continue;
    }
    if (comp.max_column_mass < options.min_mass * c.z() - 1e-9) {
      ++local.rejected_mass;
      continue;
    }
    std::sort(comp.voxels.begin(), comp.voxels.end());
    result.push_back(std::move(comp));
  }
  std::stable_sort(result.begin(), result.end(), [](const VoxelComponent& a, const VoxelComponent& b) {
    return a.voxels.size() > b.voxels.size();
  });
  local.accepted = static_cast<int>(result.size());
  if (stats) *stats = local;
  return result;
}

// ---------------------------------------------------------------------------

cv::Mat ReprojectVoxels(const VoxelGrid& grid, const std::vector<int>& voxels, const sq::Camera& camera) {
  cv::Mat mask = cv::Mat::zeros(camera.height(), camera.width(), CV_8UC1);
  if (voxels.empty()) return mask;
  // Project the lattice points of the voxels' bounding box once; each voxel
  // then looks its 8 corners up.
  Eigen::Vector3i lo = grid.Cell(voxels.front()), hi = lo;
  for (int i : voxels) {
    const Eigen::Vector3i p = grid.Cell(i);
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const Eigen::Vector3i n = hi - lo + Eigen::Vector3i::Constant(2);  // lattice points per axis
  constexpr int kShift = 4;  // fixed-point bits of the polygon vertices
  constexpr double kOne = 1 << kShift;
  const FastProjector project(camera);
  std::vector<cv::Point> lattice(static_cast<std::size_t>(n.prod()));
  std::vector<std::uint8_t> valid(lattice.size(), 0);
  const Eigen::Vector3d& s = grid.voxel_size();
  // Keep vertices far outside the image from overflowing the fixed point.
  const double limit = 4.0 * std::max(camera.width(), camera.height()) + 64;
  for (int a = 0; a < n.x(); ++a)
    for (int b = 0; b < n.y(); ++b)
      for (int z = 0; z < n.z(); ++z) {
        const Eigen::Vector3d X =
            grid.origin() + Eigen::Vector3d(lo.x() + a, lo.y() + b, lo.z() + z).cwiseProduct(s);
        Eigen::Vector2d p;
        const std::size_t k = (static_cast<std::size_t>(a) * n.y() + b) * n.z() + z;
        if (!project(camera.WorldToCamera(X), &p)) continue;
        p = p.cwiseMax(Eigen::Vector2d::Constant(-limit)).cwiseMin(Eigen::Vector2d::Constant(limit));
        lattice[k] = cv::Point(static_cast<int>(std::lround(p.x() * kOne)),
                               static_cast<int>(std::lround(p.y() * kOne)));
        valid[k] = 1;
      }
  std::array<cv::Point, 8> corners;
  cv::Point hull[16];
  for (int i : voxels) {
    const Eigen::Vector3i p = grid.Cell(i) - lo;
    bool ok = true;
    int m = 0;
    for (int corner = 0; corner < 8 && ok; ++corner) {
      const std::size_t k = (static_cast<std::size_t>(p.x() + (corner & 1)) * n.y() +
                             (p.y() + ((corner >> 1) & 1))) * n.z() +
                            (p.z() + ((corner >> 2) & 1));
      ok = valid[k] != 0;
      corners[m++] = lattice[k];
    }
    if (!ok) continue;
    const int h = ConvexHull8(corners, m, hull);
    cv::fillConvexPoly(mask, hull, h, cv::Scalar(255), cv::LINE_8, kShift);
  }
  return mask;
}

}  // namespace mvpose
