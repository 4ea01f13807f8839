//! COLMAP models (`cameras`, `images`, `points3D`, `.txt` and `.bin`) and dense depth maps.
