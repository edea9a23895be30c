// Oriented chamfer distances, method/exemplar.md §4 (E2), (E3).
#include "mvpose/exemplar/chamfer.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <limits>
#include <stdexcept>
#include <string>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define MVPOSE_X86_GATHER 1
#endif

namespace mvpose::exemplar {
namespace {

void CheckDt(const OrientedDistanceTransform& dt, const char* what) {
  if (dt.empty()) throw std::invalid_argument(std::string(what) + " is empty");
}

// The running sums of a reverse term (E3).
struct ReverseSums {
  double sum = 0;
  int count = 0;
  bool bad_bin = false;
};

// The score from the forward term and the reverse sums; throws (naming
// `who`) if a scene point had a bin >= bins.
BiChamferScore FinishScore(float forward, const ReverseSums& r, const char* who) {
  if (r.bad_bin) throw std::invalid_argument(std::string(who) + ": scene.points has a bin >= bins");
  BiChamferScore score;
  score.forward = forward;
  score.reverse_points = r.count;
  score.reverse = r.count > 0 ? static_cast<float>(r.sum / r.count) : 0.f;
  return score;
}

// The scene pixels an exemplar DT's roi covers when placed at loc: columns
// [x_begin, x_end), rows [y_begin, y_end) clipped to the scene's rows.
struct SceneBox {
  int x_begin, x_end, y_begin, y_end;
};

// Checks scene.row_begin against the roi and the points (throws naming
// `who`) and returns the box of `roi` placed at loc in the scene.
SceneBox BoxInScene(const cv::Rect& roi, int loc_x, int loc_y, const EdgeMap& scene, const char* who) {
  if (scene.row_begin.size() != static_cast<std::size_t>(scene.roi.height) + 1 ||
      scene.row_begin.back() != static_cast<int>(scene.points.size()) || scene.row_begin.front() != 0) {
    throw std::invalid_argument(std::string(who) + ": scene.row_begin does not match scene.roi and scene.points");
  }
  SceneBox b;
  b.x_begin = roi.x + loc_x;
  b.x_end = b.x_begin + roi.width;
  b.y_begin = std::max(roi.y + loc_y, scene.roi.y);
  b.y_end = std::max(b.y_begin, std::min(roi.y + loc_y + roi.height, scene.roi.y + scene.roi.height));
  return b;
}

// Calls visit(point, y) for the scene points inside the box, row by row
// (points of a row are sorted by x); throws (naming `who`) for a row index
// that is not monotonic.
template <typename Visit>
void ForEachPointInBox(const EdgeMap& scene, const SceneBox& box, const char* who, Visit&& visit) {
  const EdgePoint* points = scene.points.data();
  for (int y = box.y_begin; y < box.y_end; ++y) {
    const int b = scene.row_begin[y - scene.roi.y], e = scene.row_begin[y - scene.roi.y + 1];
    if (b > e) throw std::invalid_argument(std::string(who) + ": scene.row_begin is not monotonic");
    const EdgePoint* it =
        std::lower_bound(points + b, points + e, box.x_begin, [](const EdgePoint& p, int x) { return p.x < x; });
    for (; it != points + e && it->x < box.x_end; ++it) visit(*it, y);
  }
}

// Sum of data[base + off[i]], i < n, as doubles (exact, see ChamferTable).
double SumAtOffsets(const float* data, std::int32_t base, const std::int32_t* off, std::size_t n) {
  double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
  std::size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    s0 += static_cast<double>(data[base + off[i]]);
    s1 += static_cast<double>(data[base + off[i + 1]]);
    s2 += static_cast<double>(data[base + off[i + 2]]);
    s3 += static_cast<double>(data[base + off[i + 3]]);
  }
  for (; i < n; ++i) s0 += static_cast<double>(data[base + off[i]]);
  return (s0 + s1) + (s2 + s3);
}

#ifdef MVPOSE_X86_GATHER
// GCC's unmasked AVX-512 gathers, conversions and extracts start from an
// "undefined" register that -Wuninitialized flags; the masked forms with an
// explicit zero do the same work.
__attribute__((target("avx512f"))) inline __m512d HalfToDouble(__m512 v, int half) {
  const __m256d bits = _mm512_maskz_extractf64x4_pd(0xf, _mm512_castps_pd(v), half);
  return _mm512_maskz_cvtps_pd(0xff, _mm256_castpd_ps(bits));
}

__attribute__((target("avx512f"))) inline __m256i LowHalf(__m512i v) {
  return _mm512_maskz_extracti64x4_epi64(0xf, v, 0);
}

// The reverse term of ChamferBi over the scene points [begin, end) (whole
// rows of the exemplar DT's roi): 16 points at a time, their coordinates and
// bins loaded from the 6-byte EdgePoints (48 16-bit words in two registers,
// sorted into x, y and bin by one two-register permute each), the points
// outside [x_begin, x_end) masked off. dt points at the exemplar DT's values,
// with the roi's origin at (ox, oy) in the scene and w x h pixels per channel.
__attribute__((target("avx512f,avx512bw"))) ReverseSums ReverseAvx512(const EdgePoint* begin,
                                                                       const EdgePoint* end, int x_begin, int x_end,
                                                                       int ox, int oy, const float* dt, int w, int h,
                                                                       int bins, float crop_px) {
  static_assert(sizeof(EdgePoint) == 6 && offsetof(EdgePoint, y) == 2 && offsetof(EdgePoint, bin) == 4);
  constexpr __mmask16 kAll = 0xffff;  // the masked forms, see HalfToDouble
  const std::int16_t* words = reinterpret_cast<const std::int16_t*>(begin);
  const std::size_t n = static_cast<std::size_t>(end - begin);
  // Word k of the 16 selected: word 3 k + field of the 48 in two registers
  // (index bit 5 selects the second); x, y, bin.
  alignas(64) static constexpr std::int16_t kPick[3][32] = {
      {0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 30, 33, 36, 39, 42, 45, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0},
      {1, 4, 7, 10, 13, 16, 19, 22, 25, 28, 31, 34, 37, 40, 43, 46, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0},
      {2, 5, 8, 11, 14, 17, 20, 23, 26, 29, 32, 35, 38, 41, 44, 47, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0}};
  const __m512i pick_x = _mm512_load_si512(kPick[0]), pick_y = _mm512_load_si512(kPick[1]);
  const __m512i pick_bin = _mm512_load_si512(kPick[2]);
  const __m512 zero = _mm512_setzero_ps();
  const __m512i vxb = _mm512_set1_epi32(x_begin), vxe = _mm512_set1_epi32(x_end);
  const __m512i vox = _mm512_set1_epi32(ox), voy = _mm512_set1_epi32(oy), vw = _mm512_set1_epi32(w);
  const __m512i vbins = _mm512_set1_epi32(bins), vlast = _mm512_set1_epi32(bins - 1);
  const __m512i any_row = _mm512_set1_epi32(bins * h);
  const __m512i vh = _mm512_set1_epi32(h);
  const __m512 vcrop = _mm512_set1_ps(crop_px);
  __m512d a0 = _mm512_setzero_pd(), a1 = _mm512_setzero_pd();
  ReverseSums out;
  __mmask16 bad = 0;
  for (std::size_t i = 0; i < n; i += 16) {
    const std::size_t left = n - i;
    const __mmask16 valid = left >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << left) - 1u);
    const std::size_t used = 3 * std::min<std::size_t>(left, 16);  // words of the valid points
    const auto first = static_cast<__mmask32>(used >= 32 ? 0xffffffffu : (1u << used) - 1u);
    const auto second = static_cast<__mmask32>(used > 32 ? (1u << (used - 32)) - 1u : 0u);
    const __m512i lo = _mm512_maskz_loadu_epi16(first, words + 3 * i);
    const __m512i hi = _mm512_maskz_loadu_epi16(second, words + 3 * i + 32);
    const __m512i x = _mm512_maskz_cvtepi16_epi32(kAll, LowHalf(_mm512_permutex2var_epi16(lo, pick_x, hi)));
    const __m512i y = _mm512_maskz_cvtepi16_epi32(kAll, LowHalf(_mm512_permutex2var_epi16(lo, pick_y, hi)));
    // The bin word is bin | reserved << 8.
    const __m512i bin = _mm512_and_si512(
        _mm512_maskz_cvtepu16_epi32(kAll, LowHalf(_mm512_permutex2var_epi16(lo, pick_bin, hi))),
        _mm512_set1_epi32(0xff));
    const __mmask16 in_x = _mm512_mask_cmpge_epi32_mask(valid, x, vxb) & _mm512_cmplt_epi32_mask(x, vxe);
    if (!in_x) continue;
    const __m512i cx = _mm512_sub_epi32(x, vox), cy = _mm512_sub_epi32(y, voy);
    const __m512i any_at = _mm512_add_epi32(_mm512_mullo_epi32(_mm512_add_epi32(any_row, cy), vw), cx);
    const __m512 any = _mm512_mask_i32gather_ps(zero, in_x, any_at, dt, 4);
    const __mmask16 take = _mm512_mask_cmp_ps_mask(in_x, any, vcrop, _CMP_LE_OQ);
    if (!take) continue;
    bad |= _mm512_mask_cmpge_epi32_mask(take, bin, vbins);
    const __m512i b = _mm512_maskz_min_epi32(kAll, bin, vlast);
    const __m512i bin_at = _mm512_add_epi32(_mm512_mullo_epi32(_mm512_add_epi32(_mm512_mullo_epi32(b, vh), cy), vw), cx);
    const __m512 v = _mm512_mask_i32gather_ps(zero, take, bin_at, dt, 4);
    a0 = _mm512_add_pd(a0, HalfToDouble(v, 0));
    a1 = _mm512_add_pd(a1, HalfToDouble(v, 1));
    out.count += __builtin_popcount(static_cast<unsigned>(take));
  }
  alignas(64) double lanes[8];
  _mm512_store_pd(lanes, _mm512_add_pd(a0, a1));
  out.sum = ((lanes[0] + lanes[1]) + (lanes[2] + lanes[3])) + ((lanes[4] + lanes[5]) + (lanes[6] + lanes[7]));
  out.bad_bin = bad != 0;
  return out;
}
#endif

}  // namespace

bool GatherKernelAvailable(GatherKernel kernel) {
  switch (kernel) {
    case GatherKernel::kScalar:
      return true;
    case GatherKernel::kAvx512: {
#ifdef MVPOSE_X86_GATHER
      static const bool available = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw");
      return available;
#else
      return false;
#endif
    }
  }
  return false;
}

GatherKernel BestGatherKernel() {
  static const GatherKernel best = [] {
    // MVPOSE_GATHER=scalar chooses the scalar loops (comparisons).
    if (const char* env = std::getenv("MVPOSE_GATHER"); env && std::string(env) == "scalar") return GatherKernel::kScalar;
    return GatherKernelAvailable(GatherKernel::kAvx512) ? GatherKernel::kAvx512 : GatherKernel::kScalar;
  }();
  return best;
}

const char* GatherKernelName(GatherKernel kernel) {
  switch (kernel) {
    case GatherKernel::kScalar:
      return "scalar";
    case GatherKernel::kAvx512:
      return "avx512";
  }
  return "?";
}

cv::Rect PointBounds(std::span<const EdgePoint> points) {
  if (points.empty()) return {};
  int x0 = points[0].x, x1 = x0, y0 = points[0].y, y1 = y0;
  for (const EdgePoint& p : points) {
    x0 = std::min<int>(x0, p.x);
    x1 = std::max<int>(x1, p.x);
    y0 = std::min<int>(y0, p.y);
    y1 = std::max<int>(y1, p.y);
  }
  return cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1);
}

ChamferTable::ChamferTable(const OrientedDistanceTransform& dt, const cv::Rect& point_bounds) : dt_(&dt) {
  CheckDt(dt, "ChamferTable: dt");
  const cv::Rect& r = dt.roi();
  int pad_right = 0, pad_bottom = 0;
  if (!point_bounds.empty()) {
    pad_left_ = std::max(0, -point_bounds.x);
    pad_top_ = std::max(0, -point_bounds.y);
    pad_right = std::max(0, point_bounds.x + point_bounds.width - 1);
    pad_bottom = std::max(0, point_bounds.y + point_bounds.height - 1);
  }
  width_ = r.width + pad_left_ + pad_right;
  height_ = r.height + pad_top_ + pad_bottom;
  const std::int64_t values = static_cast<std::int64_t>(dt.bins()) * width_ * height_;
  if (values > std::numeric_limits<std::int32_t>::max()) {
    throw std::invalid_argument("ChamferTable: the padded DT would hold " + std::to_string(values) +
                                " values, more than 2^31 (roi " + std::to_string(r.width) + "x" +
                                std::to_string(r.height) + ")");
  }
  padded_.assign(static_cast<std::size_t>(values), dt.truncation());
  const float* src = dt.Data();
  for (int b = 0; b < dt.bins(); ++b) {
    for (int y = 0; y < r.height; ++y) {
      const float* row = src + (static_cast<std::size_t>(b) * r.height + y) * r.width;
      std::copy(row, row + r.width,
                padded_.begin() + static_cast<std::ptrdiff_t>(
                                      (static_cast<std::size_t>(b) * height_ + y + pad_top_) * width_ + pad_left_));
    }
  }
}

std::size_t ChamferTable::bytes() const {
  return padded_.size() * sizeof(float) + offsets_.size() * sizeof(std::int32_t) + sets_.size() * sizeof(Set);
}

void ChamferTable::Reserve(std::size_t sets, std::size_t points) {
  sets_.reserve(sets);
  offsets_.reserve(points);
}

std::uint32_t ChamferTable::Add(std::span<const EdgePoint> points, int stride) {
  if (stride < 1) throw std::invalid_argument("ChamferTable::Add: stride must be >= 1");
  const OrientedDistanceTransform& dt = *dt_;
  const std::int64_t w = width_, h = height_;
  const std::size_t step = static_cast<std::size_t>(stride);
  for (std::size_t i = 0; i < points.size(); i += step) {
    if (points[i].bin >= dt.bins()) {
      throw std::invalid_argument("ChamferTable::Add: points has a bin >= dt.bins() (" +
                                  std::to_string(dt.bins()) + ")");
    }
  }
  Set s;
  s.points = points;
  s.stride = stride;
  s.begin = static_cast<std::uint32_t>(offsets_.size());
  bool first = true;
  for (std::size_t i = 0; i < points.size(); i += step) {
    const EdgePoint& p = points[i];
    // Offset of the point from a location at the padded copy's origin.
    offsets_.push_back(static_cast<std::int32_t>((p.bin * h + p.y) * w + p.x));
    s.x0 = first ? p.x : std::min<int>(s.x0, p.x);
    s.x1 = first ? p.x : std::max<int>(s.x1, p.x);
    s.y0 = first ? p.y : std::min<int>(s.y0, p.y);
    s.y1 = first ? p.y : std::max<int>(s.y1, p.y);
    first = false;
  }
  s.count = static_cast<std::uint32_t>(offsets_.size()) - s.begin;
  sets_.push_back(s);
  return static_cast<std::uint32_t>(sets_.size() - 1);
}

float ChamferTable::Uni(std::uint32_t set, int loc_x, int loc_y) const {
  const Set& s = sets_[set];
  const cv::Rect& r = dt_->roi();
  // The location in the padded copy.
  const int x = loc_x - r.x + pad_left_, y = loc_y - r.y + pad_top_;
  if (s.count == 0 || x + s.x0 < 0 || x + s.x1 >= width_ || y + s.y0 < 0 || y + s.y1 >= height_)
    return ChamferUni(s.points, s.stride, loc_x, loc_y, *dt_);
  const double sum = SumAtOffsets(padded_.data(), y * width_ + x, offsets_.data() + s.begin, s.count);
  return static_cast<float>(sum / static_cast<double>(s.count));
}

float ChamferUni(std::span<const EdgePoint> points, int stride, int loc_x, int loc_y,
                 const OrientedDistanceTransform& dt) {
  if (stride < 1) throw std::invalid_argument("ChamferUni: stride must be >= 1");
  CheckDt(dt, "ChamferUni: dt");
  if (points.empty()) return dt.truncation();
  const int last_bin = dt.bins() - 1;
  bool bad_bin = false;
  // The bin check is folded into a flag so that the loop body stays branch-free
  // apart from the roi test; four accumulators break the dependency chain of
  // the sum (the loop is bound by add latency otherwise).
  auto lookup = [&](const EdgePoint& p) {
    bad_bin |= p.bin > last_bin;
    return static_cast<double>(dt.At(loc_x + p.x, loc_y + p.y, std::min<int>(p.bin, last_bin)));
  };
  const std::size_t n = points.size();
  const std::size_t step = static_cast<std::size_t>(stride);
  double s0 = 0, s1 = 0, s2 = 0, s3 = 0;
  std::size_t i = 0;
  for (; i + 3 * step < n; i += 4 * step) {
    s0 += lookup(points[i]);
    s1 += lookup(points[i + step]);
    s2 += lookup(points[i + 2 * step]);
    s3 += lookup(points[i + 3 * step]);
  }
  for (; i < n; i += step) s0 += lookup(points[i]);
  const std::size_t count = (n - 1) / step + 1;
  if (bad_bin) {
    throw std::invalid_argument("ChamferUni: points has a bin >= dt.bins() (" +
                                std::to_string(dt.bins()) + ")");
  }
  return static_cast<float>(((s0 + s1) + (s2 + s3)) / static_cast<double>(count));
}

OrientedDistanceTransform ExemplarDistanceTransform(std::span<const EdgePoint> points,
                                                    int orientation_bins,
                                                    int orientation_tolerance_bins,
                                                    float truncation, int margin) {
  if (points.empty()) throw std::invalid_argument("ExemplarDistanceTransform: points is empty");
  if (margin < 0) throw std::invalid_argument("ExemplarDistanceTransform: margin must be >= 0");
  const cv::Rect box = PointBounds(points);
  const cv::Rect roi(box.x - margin, box.y - margin, box.width + 2 * margin, box.height + 2 * margin);
  return OrientedDistanceTransform::ComputeFromPoints(points, roi, orientation_bins,
                                                      orientation_tolerance_bins, truncation);
}

BiChamferScore ChamferBi(std::span<const EdgePoint> exemplar,
                         const OrientedDistanceTransform& exemplar_dt, int loc_x, int loc_y,
                         const EdgeMap& scene, const OrientedDistanceTransform& scene_dt,
                         float crop_px) {
  CheckDt(exemplar_dt, "ChamferBi: exemplar_dt");
  CheckDt(scene_dt, "ChamferBi: scene_dt");
  if (exemplar_dt.bins() != scene_dt.bins() || scene.orientation_bins != scene_dt.bins()) {
    throw std::invalid_argument("ChamferBi: exemplar_dt, scene and scene_dt must have the same bins");
  }
  return ChamferBi(ChamferUni(exemplar, 1, loc_x, loc_y, scene_dt), exemplar_dt, loc_x, loc_y, scene, crop_px);
}

BiChamferScore ChamferBi(float forward, const OrientedDistanceTransform& exemplar_dt, int loc_x, int loc_y,
                         const EdgeMap& scene, float crop_px, GatherKernel kernel) {
  CheckDt(exemplar_dt, "ChamferBi: exemplar_dt");
  if (exemplar_dt.bins() != scene.orientation_bins) {
    throw std::invalid_argument("ChamferBi: exemplar_dt and scene must have the same bins");
  }
  if (!(crop_px >= 0) || !(crop_px < exemplar_dt.truncation())) {
    throw std::invalid_argument("ChamferBi: crop_px must be in [0, exemplar_dt.truncation())");
  }
  // Reverse term: scene points inside the exemplar DT's roi placed at loc.
  const cv::Rect& er = exemplar_dt.roi();
  const SceneBox box = BoxInScene(er, loc_x, loc_y, scene, "ChamferBi");
#ifdef MVPOSE_X86_GATHER
  if (kernel == GatherKernel::kAvx512 && box.y_begin < box.y_end) {
    if (!GatherKernelAvailable(kernel)) throw std::invalid_argument("ChamferBi: this CPU has no AVX-512");
    // All rows at once (the same points and sum as the loop below).
    for (int y = box.y_begin; y < box.y_end; ++y)
      if (scene.row_begin[y - scene.roi.y] > scene.row_begin[y - scene.roi.y + 1])
        throw std::invalid_argument("ChamferBi: scene.row_begin is not monotonic");
    const EdgePoint* points = scene.points.data();
    const ReverseSums r = ReverseAvx512(points + scene.row_begin[box.y_begin - scene.roi.y],
                                        points + scene.row_begin[box.y_end - scene.roi.y], box.x_begin, box.x_end,
                                        er.x + loc_x, er.y + loc_y, exemplar_dt.Data(), er.width, er.height,
                                        exemplar_dt.bins(), crop_px);
    return FinishScore(forward, r, "ChamferBi");
  }
#else
  (void)kernel;
#endif
  const int last_bin = exemplar_dt.bins() - 1;
  ReverseSums r;
  ForEachPointInBox(scene, box, "ChamferBi", [&](const EdgePoint& p, int y) {
    const int ex = p.x - loc_x, ey = y - loc_y;
    if (exemplar_dt.AtAny(ex, ey) > crop_px) return;
    r.bad_bin |= p.bin > last_bin;
    r.sum += exemplar_dt.At(ex, ey, std::min<int>(p.bin, last_bin));
    ++r.count;
  });
  return FinishScore(forward, r, "ChamferBi");
}

BiChamferScore ChamferBiDirect(std::span<const EdgePoint> exemplar, int loc_x, int loc_y, const EdgeMap& scene,
                               const OrientedDistanceTransform& scene_dt, int orientation_tolerance_bins,
                               float truncation, int margin, float crop_px) {
  CheckDt(scene_dt, "ChamferBiDirect: scene_dt");
  const int bins = scene.orientation_bins;
  if (scene_dt.bins() != bins) throw std::invalid_argument("ChamferBiDirect: scene and scene_dt must have the same bins");
  if (exemplar.empty()) throw std::invalid_argument("ChamferBiDirect: exemplar points are empty");
  if (margin < 0) throw std::invalid_argument("ChamferBiDirect: margin must be >= 0");
  if (orientation_tolerance_bins < 0)
    throw std::invalid_argument("ChamferBiDirect: orientation_tolerance_bins must be >= 0");
  if (!std::isfinite(truncation) || !(truncation > 0))
    throw std::invalid_argument("ChamferBiDirect: truncation must be finite and > 0");
  if (!(crop_px >= 0) || !(crop_px < truncation))
    throw std::invalid_argument("ChamferBiDirect: crop_px must be in [0, truncation)");
  // The exemplar's points by bin, as columns.
  std::vector<int> start(static_cast<std::size_t>(bins) + 1, 0);
  for (const EdgePoint& p : exemplar) {
    if (p.bin >= bins) throw std::invalid_argument("ChamferBiDirect: exemplar has a bin >= scene.orientation_bins");
    ++start[p.bin + 1u];
  }
  for (int b = 0; b < bins; ++b) start[b + 1] += start[b];
  std::vector<int> xs(exemplar.size()), ys(exemplar.size());
  {
    std::vector<int> cursor(start.begin(), start.end() - 1);
    for (const EdgePoint& p : exemplar) {
      const int k = cursor[p.bin]++;
      xs[k] = p.x;
      ys[k] = p.y;
    }
  }
  const int span = std::min(2 * orientation_tolerance_bins + 1, bins);  // bins feeding a channel
  const cv::Rect box = PointBounds(exemplar);
  const cv::Rect er(box.x - margin, box.y - margin, box.width + 2 * margin, box.height + 2 * margin);

  const SceneBox scene_box = BoxInScene(er, loc_x, loc_y, scene, "ChamferBiDirect");
  constexpr int kNone = std::numeric_limits<int>::max();
  std::vector<int> least(static_cast<std::size_t>(bins));  // least squared distance per bin
  // The transform's value from a least squared distance (exact below 2^24).
  const auto value = [truncation](int d2) {
    return d2 == kNone ? truncation : std::min(std::sqrt(static_cast<float>(d2)), truncation);
  };
  ReverseSums r;
  ForEachPointInBox(scene, scene_box, "ChamferBiDirect", [&](const EdgePoint& p, int y) {
    const int ex = p.x - loc_x, ey = y - loc_y;
    int any = kNone;
    for (int b = 0; b < bins; ++b) {
      int m = kNone;
      for (int k = start[b]; k < start[b + 1]; ++k) {
        const int dx = xs[k] - ex, dy = ys[k] - ey;
        m = std::min(m, dx * dx + dy * dy);
      }
      least[b] = m;
      any = std::min(any, m);
    }
    if (value(any) > crop_px) return;
    r.bad_bin |= p.bin >= bins;
    const int c = std::min<int>(p.bin, bins - 1);
    int m = kNone;
    for (int k = 0; k < span; ++k) m = std::min(m, least[((c - orientation_tolerance_bins + k) % bins + bins) % bins]);
    r.sum += value(m);
    ++r.count;
  });
  return FinishScore(ChamferUni(exemplar, 1, loc_x, loc_y, scene_dt), r, "ChamferBiDirect");
}

float ChamferBetween(std::span<const EdgePoint> a, const OrientedDistanceTransform& dt_a,
                     std::span<const EdgePoint> b, const OrientedDistanceTransform& dt_b) {
  CheckDt(dt_a, "ChamferBetween: dt_a");
  CheckDt(dt_b, "ChamferBetween: dt_b");
  if (dt_a.bins() != dt_b.bins()) {
    throw std::invalid_argument("ChamferBetween: dt_a and dt_b must have the same bins");
  }
  return ChamferUni(a, 1, 0, 0, dt_b) + ChamferUni(b, 1, 0, 0, dt_a);
}

}  // namespace mvpose::exemplar
