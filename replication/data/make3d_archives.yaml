# Default archive list for `python -m replication data fetch`.
#
# The four Make3D Dataset-1 archives listed on http://make3d.cs.cornell.edu/data.html.
# Train400 holds the 400 training images used by both papers; Test134 the 134 test images.
#
# Fields per archive:
#   name     local file name under DEST/archives/
#   url      where to download it (`--base-url` swaps everything before the file name)
#   size     exact size in bytes, or null if unknown
#   sha256   hex SHA-256 of the archive, or null if unknown
#   extract  unpack into DEST (default true)
#
# Sizes and hashes are not published; they stay null until someone records them from a
# verified download (DEST/manifest.json lists both after a fetch).
archives:
  - name: Train400Img.tar.gz
    url: http://make3d.cs.cornell.edu/data/Train400Img.tar.gz
    size: null
    sha256: null
  - name: Train400Depth.tgz
    url: http://make3d.cs.cornell.edu/data/Train400Depth.tgz
    size: null
    sha256: null
  - name: Test134.tar.gz
    url: http://make3d.cs.cornell.edu/data/Test134.tar.gz
    size: null
    sha256: null
  - name: Test134Depth.tar.gz
    url: http://make3d.cs.cornell.edu/data/Test134Depth.tar.gz
    size: null
    sha256: null
