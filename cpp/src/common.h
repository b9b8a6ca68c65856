// Internal helpers shared by the wrappers (may include ViSP/OpenCV: never included by bridge.h).
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>
#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpException.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpImage.h>

#include "vs3d/bridge.h"
#include "vs3d/src/vision/ffi.rs.h"

namespace vs3d {
namespace detail {

// Run `f`, turning every C++ exception into std::runtime_error("<where>: <message>") so that cxx
// reports it as a Rust Err with ViSP's (or OpenCV's) own message.
template <typename F> auto guarded(const char *where, F &&f) -> decltype(f())
{
  try {
    return f();
  } catch (const vpException &e) {
    throw std::runtime_error(std::string(where) + ": ViSP error: " + e.getStringMessage());
  } catch (const cv::Exception &e) {
    throw std::runtime_error(std::string(where) + ": OpenCV error: " + e.what());
  } catch (const std::exception &e) {
    throw std::runtime_error(std::string(where) + ": " + e.what());
  } catch (...) {
    throw std::runtime_error(std::string(where) + ": unknown C++ exception");
  }
}

// Check an 8-bit grey buffer description (the Rust side checks too; this is the last line).
inline void check_grey(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                       std::uint32_t stride)
{
  if (width == 0 || height == 0)
    throw std::invalid_argument("empty image (" + std::to_string(width) + "x" + std::to_string(height) + ")");
  if (stride < width)
    throw std::invalid_argument("stride " + std::to_string(stride) + " < width " + std::to_string(width));
  const std::size_t need = static_cast<std::size_t>(stride) * (height - 1) + width;
  if (grey.size() < need)
    throw std::invalid_argument("grey buffer holds " + std::to_string(grey.size()) + " bytes, " +
                                std::to_string(need) + " needed for " + std::to_string(width) + "x" +
                                std::to_string(height) + " stride " + std::to_string(stride));
}

// Copy into a ViSP image (vpImage has no stride, so a copy is needed anyway).
inline vpImage<unsigned char> to_vp_image(rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                          std::uint32_t height, std::uint32_t stride)
{
  check_grey(grey, width, height, stride);
  vpImage<unsigned char> I(height, width);
  for (std::uint32_t r = 0; r < height; ++r) {
    const std::uint8_t *src = grey.data() + static_cast<std::size_t>(r) * stride;
    std::copy(src, src + width, I[r]);
  }
  return I;
}

// Wrap without copying: valid only while `grey` is alive (the callee must copy, as
// vpKltOpencv does with I.copyTo()).
inline cv::Mat to_cv_header(rust::Slice<const std::uint8_t> grey, std::uint32_t width, std::uint32_t height,
                            std::uint32_t stride)
{
  check_grey(grey, width, height, stride);
  return cv::Mat(static_cast<int>(height), static_cast<int>(width), CV_8UC1,
                 const_cast<std::uint8_t *>(grey.data()), static_cast<std::size_t>(stride));
}

inline vpHomogeneousMatrix to_vp(const Pose &p)
{
  vpHomogeneousMatrix M;
  for (unsigned int r = 0; r < 4; ++r)
    for (unsigned int c = 0; c < 4; ++c)
      M[r][c] = p.m[4 * r + c];
  // vpHomogeneousMatrix checks nothing here; validate the last row and the rotation.
  if (M[3][0] != 0.0 || M[3][1] != 0.0 || M[3][2] != 0.0 || M[3][3] != 1.0)
    throw std::invalid_argument("pose: last row must be [0 0 0 1]");
  if (!M.isAnHomogeneousMatrix(1e-6))
    throw std::invalid_argument("pose: the 3x3 block is not a rotation matrix (tolerance 1e-6)");
  return M;
}

inline Pose from_vp(const vpHomogeneousMatrix &M)
{
  Pose p{};
  for (unsigned int r = 0; r < 4; ++r)
    for (unsigned int c = 0; c < 4; ++c)
      p.m[4 * r + c] = M[r][c];
  return p;
}

inline vpCameraParameters to_vp(const CameraIntrinsics &k)
{
  if (!(k.fx > 0 && k.fy > 0) || k.width == 0 || k.height == 0)
    throw std::invalid_argument("intrinsics: fx, fy must be > 0 and the image non-empty");
  return vpCameraParameters(k.fx, k.fy, k.cx, k.cy);
}

} // namespace detail
} // namespace vs3d
