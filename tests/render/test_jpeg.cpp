// render::encode_jpeg / decode_jpeg (engine/render/jpeg.h): size and pixels
// kept within the quantisers' bound for a frame that is constant per 16 × 16
// block (the derivation is test_live_view.cpp's kMaxJpegError, quality 80),
// 4:4:4 as well as 4:2:0, higher quality no worse, and clear errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>

#include "engine/error.h"
#include "engine/render/jpeg.h"

namespace {

using namespace endo;
using namespace endo::render;

Frame blocks(int w, int h) {
  Frame f;
  f.width = w;
  f.height = h;
  f.rgba.assign(static_cast<std::size_t>(w) * h * 4, 255);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      std::uint8_t* p = &f.rgba[(static_cast<std::size_t>(y) * w + x) * 4];
      const int b = (y / 16) * 7 + (x / 16) * 3;
      p[0] = static_cast<std::uint8_t>(b * 37 % 256);
      p[1] = static_cast<std::uint8_t>(b * 91 % 256);
      p[2] = static_cast<std::uint8_t>(b * 53 % 256);
    }
  return f;
}

int max_error(const Frame& a, const Frame& b) {
  int m = 0;
  for (std::size_t i = 0; i < a.rgba.size(); ++i)
    if (i % 4 != 3) m = std::max(m, std::abs(static_cast<int>(a.rgba[i]) - static_cast<int>(b.rgba[i])));
  return m;
}

TEST(Jpeg, RoundTripKeepsSizeAndPixelsWithinTheQuantisationBound) {
  const Frame f = blocks(96, 64);
  for (bool subsample : {true, false}) {
    JpegParams p;
    p.subsample = subsample;
    const std::vector<std::uint8_t> bytes = encode_jpeg(f, p);
    ASSERT_GE(bytes.size(), 4u);
    EXPECT_EQ(bytes[0], 0xFF);
    EXPECT_EQ(bytes[1], 0xD8);  // SOI
    EXPECT_EQ(bytes[bytes.size() - 2], 0xFF);
    EXPECT_EQ(bytes.back(), 0xD9);  // EOI
    const Frame d = decode_jpeg(bytes, "round trip", false);
    ASSERT_EQ(d.width, 96);
    ASSERT_EQ(d.height, 64);
    EXPECT_LE(max_error(f, d), 5) << "subsample " << subsample;
    for (std::size_t i = 3; i < d.rgba.size(); i += 4) ASSERT_EQ(d.rgba[i], 255);
  }
  // Quality 100 (every quantiser 1): the DC error ≤ 1/16, only roundings remain.
  JpegParams best;
  best.quality = 100;
  best.subsample = false;
  EXPECT_LE(max_error(f, decode_jpeg(encode_jpeg(f, best), "q100", false)), 3);
}

TEST(Jpeg, OddSizesEncode) {
  const Frame f = blocks(33, 17);
  const Frame d = decode_jpeg(encode_jpeg(f), "odd");
  EXPECT_EQ(d.width, 33);
  EXPECT_EQ(d.height, 17);
}

TEST(Jpeg, BadInputIsAnInputError) {
  Frame empty;
  EXPECT_THROW(encode_jpeg(empty), InputError);
  Frame wrong = blocks(16, 16);
  wrong.rgba.pop_back();
  EXPECT_THROW(encode_jpeg(wrong), InputError);
  JpegParams q;
  q.quality = 101;
  EXPECT_THROW(encode_jpeg(blocks(16, 16), q), InputError);
  try {
    decode_jpeg({'P', 'N', 'G'}, "x.jpg");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "x.jpg");
  }
  // An SOI followed by garbage: libjpeg's own error, as an InputError.
  std::vector<std::uint8_t> garbage = {0xFF, 0xD8, 0xFF, 0x01, 0x02, 0x03, 0x04, 0x05};
  try {
    decode_jpeg(garbage, "g.jpg");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "g.jpg");
    EXPECT_NE(std::string(e.what()).find("libjpeg"), std::string::npos) << e.what();
  }
}

}  // namespace
