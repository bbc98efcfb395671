// JPEG encoding of rendered frames (libjpeg-turbo's libjpeg API), for the live
// view's streams (trainer/live_view.h): at 640 × 480 a JPEG is several times
// cheaper to make than render::encode_png's PNG (docs/benchmarks.md, "Live
// view"), and what browsers show in a multipart/x-mixed-replace <img>.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/render/frame.h"

namespace endo::render {

struct JpegParams {
  int quality = 80;         // [1, 100], libjpeg's jpeg_set_quality (IJG scaling of the Annex K tables)
  bool subsample = true;    // chroma 2 × 2 (4:2:0), libjpeg's default; false: 4:4:4
};

// Baseline JPEG (YCbCr, islow DCT) of the frame's RGB (alpha is dropped).
// Throws endo::InputError for an empty or inconsistent frame or quality outside [1, 100].
std::vector<std::uint8_t> encode_jpeg(const Frame& frame, const JpegParams& params = {});

// Decodes a JPEG into RGBA (alpha 255). fancy_upsampling false replicates each
// subsampled chroma sample over its 2 × 2 pixels (libjpeg's
// do_fancy_upsampling), so a frame constant over each 16 × 16 block decodes
// without chroma blending across blocks. Throws endo::InputError(where, ...)
// for bytes that are not a readable JPEG.
Frame decode_jpeg(const std::vector<std::uint8_t>& bytes, const std::string& where = "jpeg",
                  bool fancy_upsampling = true);

}  // namespace endo::render
