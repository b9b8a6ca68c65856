// Viewer: one OpenCV highgui window (cv::imshow + cv::waitKey), for `vs3d live servo --view`.
// The image is drawn on the Rust side (report::frames::render_overlay); this only shows it and
// reports the key pressed and whether the user closed the window. All calls come from one
// thread (the frame loop), as highgui requires.
#include "common.h"

#include <opencv2/highgui.hpp>

namespace vs3d {

struct Viewer::Impl {
  std::string name;
  bool shown = false;
};

Viewer::Viewer(rust::Str title) : impl_(new Impl())
{
  impl_->name = std::string(title);
  cv::namedWindow(impl_->name, cv::WINDOW_AUTOSIZE);
}

Viewer::~Viewer()
{
  try {
    cv::destroyWindow(impl_->name);
    cv::waitKey(1);
  } catch (...) {
    // Closing a window the user already closed, or a lost display: nothing left to do.
  }
}

std::unique_ptr<Viewer> new_viewer(rust::Str title)
{
  return detail::guarded("Viewer::new", [&] { return std::unique_ptr<Viewer>(new Viewer(title)); });
}

std::int32_t Viewer::show(rust::Slice<const std::uint8_t> bgr, std::uint32_t width, std::uint32_t height)
{
  return detail::guarded("Viewer::show", [&] {
    if (width == 0 || height == 0 || bgr.size() != static_cast<std::size_t>(width) * height * 3)
      throw std::invalid_argument("the view needs width x height x 3 bytes of BGR");
    const cv::Mat m(static_cast<int>(height), static_cast<int>(width), CV_8UC3, const_cast<std::uint8_t *>(bgr.data()));
    cv::imshow(impl_->name, m);
    impl_->shown = true;
    return static_cast<std::int32_t>(cv::waitKey(1));
  });
}

bool Viewer::is_open() const
{
  return detail::guarded("Viewer::is_open", [&] {
    if (!impl_->shown)
      return true;
    // GTK: 1 while the window is on screen; < 0 once the user closed it (OpenCV destroys it).
    return cv::getWindowProperty(impl_->name, cv::WND_PROP_VISIBLE) >= 1.0;
  });
}

} // namespace vs3d
