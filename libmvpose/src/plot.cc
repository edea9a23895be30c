#include "mvpose/plot.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mvpose/atomic_file.h"

namespace mvpose {
namespace {

// Margins of the plot area (pixels): room for tick labels, axis labels,
// the title and the legend.
constexpr int kLeft = 70;
constexpr int kRight = 20;
constexpr int kTop = 40;
constexpr int kBottom = 50;

// A "nice" tick step (1, 2 or 5 times a power of ten) giving about
// `target` intervals over `span`.
double NiceStep(double span, int target) {
  if (!(span > 0)) return 1.0;
  const double raw = span / target;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  const double m = raw / p;
  const double nice = m <= 1.0 ? 1.0 : m <= 2.0 ? 2.0 : m <= 5.0 ? 5.0 : 10.0;
  return nice * p;
}

std::string TickText(double v, double step) {
  char buf[32];
  const int decimals = step >= 1 ? 0 : static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, std::abs(v) < step * 1e-6 ? 0.0 : v);
  return buf;
}

const cv::Scalar kText(30, 30, 30);
const cv::Scalar kGrid(225, 225, 225);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

}  // namespace

bool PlotOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (width < kLeft + kRight + 50 || height < kTop + kBottom + 50 || width > 10000 || height > 10000) {
    return fail("plot size " + std::to_string(width) + "x" + std::to_string(height) +
                ": expected at least " + std::to_string(kLeft + kRight + 50) + "x" +
                std::to_string(kTop + kBottom + 50) + " and at most 10000x10000");
  }
  for (const auto* v : {&x_min, &x_max, &y_min, &y_max, &threshold}) {
    if (v->has_value() && !std::isfinite(**v)) return fail("plot axis limits and threshold must be finite");
  }
  if (x_min && x_max && !(*x_min < *x_max)) return fail("plot x range: expected x_min < x_max");
  if (y_min && y_max && !(*y_min < *y_max)) return fail("plot y range: expected y_min < y_max");
  return true;
}

double PlotAxes::ColumnOf(double x) const {
  return area.x + (x - x_min) / (x_max - x_min) * (area.width - 1);
}

double PlotAxes::RowOf(double y) const {
  return area.y + (y_max - y) / (y_max - y_min) * (area.height - 1);
}

PlotAxes ComputePlotAxes(const std::vector<PlotSeries>& series, const PlotOptions& options) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument(why);
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo;
  double ylo = xlo, yhi = -xlo;
  for (const PlotSeries& s : series) {
    if (s.x.size() != s.y.size()) {
      throw std::invalid_argument("plot series '" + s.label + "': x has " + std::to_string(s.x.size()) +
                                  " values, y has " + std::to_string(s.y.size()));
    }
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i])) continue;
      xlo = std::min(xlo, s.x[i]);
      xhi = std::max(xhi, s.x[i]);
      if (!std::isfinite(s.y[i])) continue;
      ylo = std::min(ylo, s.y[i]);
      yhi = std::max(yhi, s.y[i]);
    }
  }
  if (options.threshold) {
    ylo = std::min(ylo, *options.threshold);
    yhi = std::max(yhi, *options.threshold);
  }
  if (!std::isfinite(xlo)) xlo = 0, xhi = 1;
  if (!std::isfinite(ylo)) ylo = 0, yhi = 1;
  if (ylo >= 0) ylo = 0;  // errors, counts: from zero
  PlotAxes axes;
  axes.area = cv::Rect(kLeft, kTop, options.width - kLeft - kRight, options.height - kTop - kBottom);
  axes.x_min = options.x_min.value_or(xlo);
  axes.x_max = options.x_max.value_or(xhi);
  if (!(axes.x_max > axes.x_min)) axes.x_max = axes.x_min + 1;
  axes.x_step = NiceStep(axes.x_max - axes.x_min, 10);
  axes.y_min = options.y_min.value_or(ylo);
  axes.y_max = options.y_max.value_or(yhi);
  if (!(axes.y_max > axes.y_min)) axes.y_max = axes.y_min + 1;
  axes.y_step = NiceStep(axes.y_max - axes.y_min, 6);
  // Data-derived limits are rounded out to whole ticks; given ones are kept.
  if (!options.y_max) axes.y_max = std::ceil(axes.y_max / axes.y_step - 1e-9) * axes.y_step;
  if (!options.y_min) axes.y_min = std::floor(axes.y_min / axes.y_step + 1e-9) * axes.y_step;
  return axes;
}

cv::Mat DrawLinePlot(const std::vector<PlotSeries>& series, const PlotOptions& options) {
  const PlotAxes axes = ComputePlotAxes(series, options);
  cv::Mat img(options.height, options.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Rect& a = axes.area;
  auto pt = [&](double x, double y) { return cv::Point2d(axes.ColumnOf(x), axes.RowOf(y)); };
  constexpr int kShift = 4;  // sub-pixel drawing
  auto fix = [&](cv::Point2d p) {
    return cv::Point(static_cast<int>(std::lround(p.x * (1 << kShift))),
                     static_cast<int>(std::lround(p.y * (1 << kShift))));
  };

  // Grid and ticks.
  for (double y = std::ceil(axes.y_min / axes.y_step - 1e-9) * axes.y_step; y <= axes.y_max + 1e-9 * axes.y_step;
       y += axes.y_step) {
    const int row = static_cast<int>(std::lround(axes.RowOf(y)));
    cv::line(img, {a.x, row}, {a.x + a.width - 1, row}, kGrid, 1);
    cv::line(img, {a.x - 5, row}, {a.x, row}, kText, 1);
    const std::string t = TickText(y, axes.y_step);
    int base = 0;
    const cv::Size ts = cv::getTextSize(t, kFont, 0.45, 1, &base);
    cv::putText(img, t, {a.x - 8 - ts.width, row + ts.height / 2}, kFont, 0.45, kText, 1, cv::LINE_AA);
  }
  for (double x = std::ceil(axes.x_min / axes.x_step - 1e-9) * axes.x_step; x <= axes.x_max + 1e-9 * axes.x_step;
       x += axes.x_step) {
    const int col = static_cast<int>(std::lround(axes.ColumnOf(x)));
    cv::line(img, {col, a.y}, {col, a.y + a.height - 1}, kGrid, 1);
    cv::line(img, {col, a.y + a.height - 1}, {col, a.y + a.height + 4}, kText, 1);
    const std::string t = TickText(x, axes.x_step);
    int base = 0;
    const cv::Size ts = cv::getTextSize(t, kFont, 0.45, 1, &base);
    cv::putText(img, t, {col - ts.width / 2, a.y + a.height + 8 + ts.height}, kFont, 0.45, kText, 1,
                cv::LINE_AA);
  }
  cv::rectangle(img, a, kText, 1);

  // Threshold: dashed, drawn on the exact row of its value.
  if (options.threshold) {
    const int row = static_cast<int>(std::lround(axes.RowOf(*options.threshold)));
    if (row >= a.y && row < a.y + a.height) {
      for (int x = a.x + 1; x < a.x + a.width - 1; x += 12) {
        cv::line(img, {x, row}, {std::min(x + 7, a.x + a.width - 2), row}, options.threshold_colour, 1);
      }
      if (!options.threshold_label.empty()) {
        cv::putText(img, options.threshold_label, {a.x + 6, row - 5}, kFont, 0.45, options.threshold_colour, 1,
                    cv::LINE_AA);
      }
    }
  }

  // Series, clipped to the plot area.
  cv::Mat area_view = img(a);
  const cv::Point2d offset(a.x, a.y);
  for (const PlotSeries& s : series) {
    bool have_prev = false;
    cv::Point2d prev;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
        have_prev = false;
        continue;
      }
      const cv::Point2d p = pt(s.x[i], s.y[i]) - offset;
      if (have_prev) cv::line(area_view, fix(prev), fix(p), s.colour, 2, cv::LINE_AA, kShift);
      if (s.markers) cv::circle(area_view, fix(p), 3 << kShift, s.colour, -1, cv::LINE_AA, kShift);
      prev = p;
      have_prev = true;
    }
  }

  // Title, axis labels, legend.
  if (!options.title.empty()) {
    cv::putText(img, options.title, {a.x, 26}, kFont, 0.6, kText, 1, cv::LINE_AA);
  }
  if (!options.x_label.empty()) {
    int base = 0;
    const cv::Size ts = cv::getTextSize(options.x_label, kFont, 0.5, 1, &base);
    cv::putText(img, options.x_label, {a.x + (a.width - ts.width) / 2, options.height - 8}, kFont, 0.5, kText, 1,
                cv::LINE_AA);
  }
  if (!options.y_label.empty()) {
    // Vertical text: draw horizontally, then rotate.
    int base = 0;
    const cv::Size ts = cv::getTextSize(options.y_label, kFont, 0.5, 1, &base);
    cv::Mat label(ts.height + base + 4, ts.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
    cv::putText(label, options.y_label, {2, ts.height + 2}, kFont, 0.5, kText, 1, cv::LINE_AA);
    cv::Mat rotated;
    cv::rotate(label, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int x = 4;
    const int y = std::max(0, a.y + (a.height - rotated.rows) / 2);
    const cv::Rect dst(x, y, rotated.cols, std::min(rotated.rows, img.rows - y));
    rotated(cv::Rect(0, 0, dst.width, dst.height)).copyTo(img(dst));
  }
  // Legend: in one row right of the title when it fits there, else stacked
  // in the plot area's top right corner on a white box.
  int title_end = a.x;
  if (!options.title.empty()) {
    int base = 0;
    title_end += cv::getTextSize(options.title, kFont, 0.6, 1, &base).width;
  }
  std::vector<std::pair<const PlotSeries*, cv::Size>> entries;
  int row_width = 0, widest = 0;
  for (const PlotSeries& ps : series) {
    if (ps.label.empty()) continue;
    int base = 0;
    const cv::Size ts = cv::getTextSize(ps.label, kFont, 0.45, 1, &base);
    entries.emplace_back(&ps, ts);
    row_width += ts.width + 40;
    widest = std::max(widest, ts.width);
  }
  if (a.x + a.width - row_width >= title_end + 10) {
    int legend_x = a.x + a.width;
    for (auto it = entries.rbegin(); it != entries.rend(); ++it) {
      legend_x -= it->second.width + 30;
      cv::line(img, {legend_x, 22}, {legend_x + 20, 22}, it->first->colour, 2, cv::LINE_AA);
      cv::putText(img, it->first->label, {legend_x + 24, 22 + it->second.height / 2}, kFont, 0.45, kText, 1,
                  cv::LINE_AA);
      legend_x -= 10;
    }
  } else if (!entries.empty()) {
    const int line_h = 18;
    const cv::Rect box(a.x + a.width - widest - 44, a.y + 6, widest + 38,
                       static_cast<int>(entries.size()) * line_h + 8);
    cv::rectangle(img, box, cv::Scalar(255, 255, 255), cv::FILLED);
    cv::rectangle(img, box, cv::Scalar(190, 190, 190), 1);
    for (std::size_t i = 0; i < entries.size(); ++i) {
      const int y = box.y + 4 + line_h / 2 + static_cast<int>(i) * line_h;
      cv::line(img, {box.x + 6, y}, {box.x + 26, y}, entries[i].first->colour, 2, cv::LINE_AA);
      cv::putText(img, entries[i].first->label, {box.x + 30, y + entries[i].second.height / 2}, kFont, 0.45, kText,
                  1, cv::LINE_AA);
    }
  }
  return img;
}

void WriteImageFile(const std::filesystem::path& path, const cv::Mat& image) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext != ".png" && ext != ".jpg" && ext != ".jpeg" && ext != ".bmp") {
    throw std::runtime_error(path.string() + ": unsupported image extension (expected .png, .jpg or .bmp)");
  }
  std::vector<uchar> bytes;
  if (image.empty() || !cv::imencode(ext, image, bytes)) {
    throw std::runtime_error(path.string() + ": image encoding failed");
  }
  WriteFileAtomically(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace mvpose
