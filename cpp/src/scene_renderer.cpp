// SceneRenderer: textured planar rectangles rendered with vpImageSimulator and a z-buffer.
//
// Each quad is one vpImageSimulator (GRAY_SCALED). Rendering calls, per quad,
// vpImageSimulator::getImage(I, cam, zBuffer): a pixel is written when the quad is hit and its
// depth Z (camera-frame z of the ray/plane intersection) is nearer than the z-buffer (or the
// z-buffer is still negative = empty). The z-buffer is therefore the exact depth map.
//
// ViSP 3.5 behaviour worth knowing:
// - the static getImage(I, std::list<vpImageSimulator>&, cam) overload returns no depth and
//   does not reset its "nearest plane" index per pixel, so pixels that no plane covers get the
//   colour of the last hit plane's miss value (255); the per-quad z-buffer overload has neither
//   problem, hence its use here;
// - a quad is drawn only from the side where its corners [TL, TR, BR, BL] appear clockwise in
//   the image (x right, y down), i.e. n = (TR - TL) x (BL - TL) points away from the camera;
// - texture coordinates are orthogonal projections on (TR - TL) and (BL - TL): the quad must be
//   a rectangle (checked here) or the texture is sheared;
// - pixel (i, j) is sampled at its integer coordinates (u = j, v = i), no half-pixel offset.
#include "common.h"

#include <array>
#include <cmath>
#include <fstream>

#include <visp3/core/vpColVector.h>
#include <visp3/core/vpImageFilter.h>
#include <visp3/core/vpMatrix.h>
#include <visp3/io/vpImageIo.h>
#include <visp3/robot/vpImageSimulator.h>

namespace vs3d {

namespace {

// Relative tolerance on the rectangle check (edge dot product / product of lengths, and the
// parallelogram closure TL + BR = TR + BL over the quad size). 1e-6 accepts corners written with
// ~7 significant digits.
constexpr double RECTANGLE_TOL = 1e-6;

void check_rectangle(const Quad &q)
{
  double c[4][3];
  for (int k = 0; k < 4; ++k)
    for (int a = 0; a < 3; ++a) {
      c[k][a] = q.corners[3 * k + a];
      if (!std::isfinite(c[k][a]))
        throw std::invalid_argument("quad corner is not finite");
    }
  double u[3], v[3], close[3];
  for (int a = 0; a < 3; ++a) {
    u[a] = c[1][a] - c[0][a];                      // TR - TL
    v[a] = c[3][a] - c[0][a];                      // BL - TL
    close[a] = c[0][a] + c[2][a] - c[1][a] - c[3][a]; // TL + BR - TR - BL
  }
  const double lu = std::sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
  const double lv = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (!(lu > 0.0 && lv > 0.0))
    throw std::invalid_argument("quad has a zero-length edge");
  const double dot = (u[0] * v[0] + u[1] * v[1] + u[2] * v[2]) / (lu * lv);
  const double lc = std::sqrt(close[0] * close[0] + close[1] * close[1] + close[2] * close[2]);
  if (std::fabs(dot) > RECTANGLE_TOL || lc > RECTANGLE_TOL * std::max(lu, lv))
    throw std::invalid_argument("quad corners [TL, TR, BR, BL] must form a rectangle "
                                "(vpImageSimulator maps textures orthogonally)");
}

void to_corners(const Quad &q, vpColVector X[4])
{
  for (int k = 0; k < 4; ++k) {
    X[k].resize(3);
    for (int a = 0; a < 3; ++a)
      X[k][static_cast<unsigned int>(a)] = q.corners[3 * k + a];
  }
}

} // namespace

struct SceneRenderer::Impl {
  std::vector<std::unique_ptr<vpImageSimulator>> quads;
  // World corners of each quad, to skip quads entirely behind the camera: ViSP 3.5's
  // vpImageSimulator::setCameraPosition dereferences an empty clipped polygon and crashes then.
  std::vector<std::array<vpColVector, 4>> corners;
  bool bilinear = true;
  unsigned char background = 0;

  void add(const Quad &q, const vpImage<unsigned char> &texture)
  {
    check_rectangle(q);
    if (texture.getWidth() < 2 || texture.getHeight() < 2)
      throw std::invalid_argument("texture must be at least 2x2 pixels");
    vpColVector X[4];
    to_corners(q, X);
    // Band-limit the texture (Gaussian, sigma = 1 texel) before it is resampled every frame:
    // bilinear sampling of an unfiltered texture changes the local appearance with the
    // sub-texel phase of the projection, which biases KLT by a few hundredths of a pixel per
    // frame, and that bias accumulates into pixels of drift over a run. A real camera's optics
    // do the same low-pass filtering.
    vpImage<double> blurred;
    vpImageFilter::gaussianBlur(texture, blurred, 7, 1.0, true);
    vpImage<unsigned char> tex(texture.getHeight(), texture.getWidth());
    for (unsigned int i = 0; i < tex.getHeight(); ++i)
      for (unsigned int j = 0; j < tex.getWidth(); ++j) {
        const double g = blurred[i][j];
        tex[i][j] = static_cast<unsigned char>(g < 0.0 ? 0.0 : (g > 255.0 ? 255.0 : g + 0.5));
      }
    std::unique_ptr<vpImageSimulator> sim(new vpImageSimulator(vpImageSimulator::GRAY_SCALED));
    sim->init(tex, X);
    quads.push_back(std::move(sim));
    corners.push_back({X[0], X[1], X[2], X[3]});
  }
};

SceneRenderer::SceneRenderer() : impl_(new Impl()) {}
SceneRenderer::~SceneRenderer() = default;

std::unique_ptr<SceneRenderer> new_scene_renderer()
{
  return detail::guarded("SceneRenderer::new", [&] { return std::unique_ptr<SceneRenderer>(new SceneRenderer()); });
}

void SceneRenderer::add_quad_from_file(const Quad &quad, rust::Str path)
{
  detail::guarded("SceneRenderer::add_quad_from_file", [&] {
    const std::string file(path);
    {
      std::ifstream probe(file, std::ios::binary);
      if (!probe.good())
        throw std::runtime_error("texture file not found or unreadable: '" + file +
                                 "' (ViSP textures come with the Debian package visp-images-data, under "
                                 "/usr/share/visp-images-data/ViSP-images/)");
    }
    vpImage<unsigned char> texture;
    vpImageIo::read(texture, file);
    impl_->add(quad, texture);
  });
}

void SceneRenderer::add_quad_from_pixels(const Quad &quad, rust::Slice<const std::uint8_t> grey, std::uint32_t width,
                                         std::uint32_t height, std::uint32_t stride)
{
  detail::guarded("SceneRenderer::add_quad_from_pixels", [&] {
    impl_->add(quad, detail::to_vp_image(grey, width, height, stride));
  });
}

std::uint32_t SceneRenderer::num_quads() const
{
  return static_cast<std::uint32_t>(impl_->quads.size());
}

void SceneRenderer::set_bilinear(bool on) { impl_->bilinear = on; }

void SceneRenderer::set_background(std::uint8_t grey) { impl_->background = grey; }

RenderedFrame SceneRenderer::render(const CameraIntrinsics &intrinsics, const Pose &cam_from_world) const
{
  return detail::guarded("SceneRenderer::render", [&] {
    const vpCameraParameters cam = detail::to_vp(intrinsics);
    const vpHomogeneousMatrix cMw = detail::to_vp(cam_from_world);
    const unsigned int w = intrinsics.width, h = intrinsics.height;
    vpImage<unsigned char> I(h, w, impl_->background);
    vpMatrix zbuffer(h, w, -1.0);
    for (std::size_t qi = 0; qi < impl_->quads.size(); ++qi) {
      const auto &sim = impl_->quads[qi];
      bool any_in_front = false;
      for (const vpColVector &Xw : impl_->corners[qi]) {
        const double zc = cMw[2][0] * Xw[0] + cMw[2][1] * Xw[1] + cMw[2][2] * Xw[2] + cMw[2][3];
        if (zc > 1e-3)
          any_in_front = true;
      }
      if (!any_in_front)
        continue; // wholly behind the camera: nothing to draw
      sim->setInterpolationType(impl_->bilinear ? vpImageSimulator::BILINEAR_INTERPOLATION
                                                : vpImageSimulator::SIMPLE);
      sim->setCameraPosition(cMw); // corners are world coordinates: cMt = cMw
      sim->getImage(I, cam, zbuffer);
    }
    RenderedFrame out{};
    out.width = w;
    out.height = h;
    out.grey.reserve(static_cast<std::size_t>(w) * h);
    out.depth.reserve(static_cast<std::size_t>(w) * h);
    for (unsigned int i = 0; i < h; ++i)
      for (unsigned int j = 0; j < w; ++j) {
        out.grey.push_back(I[i][j]);
        const double z = zbuffer[i][j];
        out.depth.push_back(z > 0.0 ? static_cast<float>(z) : 0.0f);
      }
    return out;
  });
}

} // namespace vs3d
