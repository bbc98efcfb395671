// Reading and writing image volumes: NRRD (.nrrd, .nhdr) and MetaImage (.mha, .mhd).
//
// Files are in millimetres and LPS patient space (NRRD/ITK conventions); the
// engine is in metres: spacing and origin are divided by 1000 on read and
// multiplied by 1000 on write. Geometry follows ImageGeometry (image.h): the
// centre of voxel (i, j, k) is origin + direction * (spacing ⊙ (i, j, k)).
//
// NRRD (teem format spec, NRRD0001–NRRD0005):
//   type: every spelling of int8/uint8/int16/uint16/int32/uint32/int64/uint64,
//   float, double; dimension 3 only; sizes; space LPS, RAS or LAS (RAS → LPS
//   flips x and y of origin and directions, LAS flips y); space directions
//   (each column = axis direction × spacing, "none" rejected); space origin;
//   spacings when there are no space directions; space units "mm" only;
//   endian; encoding raw, gzip/gz, text/txt/ascii (bzip2 and hex are
//   rejected); kinds (domain/space/none/???); byte skip (≥ 0, or -1 for raw:
//   data at the end of the file); line skip; data file (detached header,
//   relative to the header's folder). Comments "#" and "key:=value" lines
//   are ignored, as are fields that do not affect the voxels (content, min,
//   max, centerings, labels, thicknesses, measurement frame, ...).
//
// MetaImage (MetaIO, as ITK reads and writes it):
//   ObjectType Image; NDims 3; DimSize; ElementSpacing; Offset = Origin =
//   Position; TransformMatrix = Rotation = Orientation; ElementType MET_CHAR,
//   MET_UCHAR, MET_SHORT, MET_USHORT, MET_INT, MET_UINT, MET_LONG, MET_ULONG
//   (4 bytes in MetaIO), MET_LONG_LONG, MET_ULONG_LONG, MET_FLOAT, MET_DOUBLE;
//   ElementNumberOfChannels 1; BinaryData (False = whitespace-separated text);
//   BinaryDataByteOrderMSB / ElementByteOrderMSB; CompressedData (zlib) with
//   optional CompressedDataSize; HeaderSize (≥ 0, or -1 for uncompressed data
//   at the end of the file); ElementDataFile LOCAL (data follows the header,
//   .mha) or a file name relative to the header's folder (.mhd + .raw);
//   DistanceUnits mm only. AnatomicalOrientation is checked for validity but,
//   as in ITK, the geometry comes from TransformMatrix alone (ITK writes "RAI"
//   for the identity direction in LPS space: the letters name where each axis
//   comes *from*).
//   TransformMatrix convention (ITK MetaImageIO): the nine numbers are read
//   row by row, and row r holds the direction cosines of image axis r. In
//   terms of ImageGeometry::direction D (columns = axes):
//   TransformMatrix[3*r + c] = D(c, r), i.e. the file lists D's columns.
//
// Strictness: the data must hold exactly sizes × sizeof(type) bytes (after
// any byte skip): fewer is "truncated", more is "header sizes do not match
// the data"; compressed data must inflate to exactly that many bytes. Every bad
// input throws endo::InputError whose where() names the file (and the header
// line and field when a field is at fault). Readers convert every voxel type
// to float for Volume (integers beyond 2^24 and doubles round to float).
//
// Writers go through endo::write_file_atomic, so a failed write leaves no
// partial file. .nhdr and .mhd write their data beside the header as
// "<stem>.raw" (raw), "<stem>.raw.gz" (NRRD gzip) or "<stem>.zraw" (MetaImage zlib).
#pragma once

#include <string>

#include "engine/anatomy/image.h"

namespace endo::anatomy {

// Voxel type on disk.
enum class VoxelType { int8, uint8, int16, uint16, int32, uint32, int64, uint64, float32, float64 };

struct VolumeWriteOptions {
  bool compress = true;                      // NRRD gzip / MetaImage zlib; false: raw
  VoxelType voxel_type = VoxelType::float32;  // integer types round to nearest (half away from zero);
                                              // a value out of the type's range (or NaN) is an InputError
};

// Reads a .nrrd, .nhdr, .mha or .mhd volume (dispatch on the extension, case-insensitive).
Volume read_volume(const std::string& path);
// Reads a volume of any voxel type as a mask: voxels > 0 become 1, all others 0.
Mask read_mask(const std::string& path);

// Writes a volume; the extension picks the format. Throws InputError for an
// unknown extension, an invalid geometry (sizes ≤ 0, spacing not finite and
// positive, singular direction, voxel count ≠ sizes) or an unwritable path.
void write_volume(const Volume& volume, const std::string& path, const VolumeWriteOptions& options = {});
// Writes a mask as uint8 (values as stored).
void write_mask(const Mask& mask, const std::string& path, bool compress = true);

}  // namespace endo::anatomy
