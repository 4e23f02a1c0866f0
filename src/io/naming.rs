//! How datasets name the files of one view: the panorama and its depth map (or layout)
//! share a name but for one marker word, `NAME` / `NAME_depth` (Structured3D, `synth`),
//! `X_rgb` / `X_depth` (Stanford2D3D), `X_color` / `X_depth`, or 3D60's
//! `N_color_0_Left_Down_0.0` / `N_depth_0_Left_Down_0.0`. Pairing files by their view
//! rather than their whole name keeps a folder holding both kinds from pairing a
//! prediction with a panorama.

use std::path::Path;

/// The words that name what a file of a view holds, between underscores.
const MARKERS: [&str; 5] = ["depth", "layout", "rgb", "color", "colour"];

/// The words of a file's stem, split at underscores.
fn words(stem: &str) -> Vec<&str> {
    stem.split('_').collect()
}

/// The view a file's stem belongs to: the stem without its last marker word
/// (`scene_1_depth` and `scene_1` are both `scene_1`; `0_color_0_Left_Down_0.0` is
/// `0_0_Left_Down_0.0`, as is `0_depth_0_Left_Down_0.0`).
pub fn view_of(stem: &str) -> String {
    let mut words = words(stem);
    if let Some(i) = words
        .iter()
        .rposition(|w| MARKERS.iter().any(|m| w.eq_ignore_ascii_case(m)))
    {
        words.remove(i);
    }
    words.join("_")
}

/// Whether `stem` has `marker` (e.g. `depth`) among its words.
pub fn is_marked(stem: &str, marker: &str) -> bool {
    words(stem).iter().any(|w| w.eq_ignore_ascii_case(marker))
}

/// Whether `path` holds a depth map rather than a panorama: an EXR, a 16-bit grey PNG
/// (from its header alone), or a file whose name says `depth`. A file that cannot be
/// read is not one (its reader names the problem).
pub fn is_depth_map(path: &Path) -> bool {
    let stem = path.file_stem().map(|s| s.to_string_lossy());
    if stem.is_some_and(|s| is_marked(&s, "depth")) {
        return true;
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("exr") => true,
        Some(e) if e.eq_ignore_ascii_case("png") => image::ImageReader::open(path)
            .ok()
            .and_then(|r| r.with_guessed_format().ok())
            .and_then(|r| r.into_decoder().ok())
            .is_some_and(|d| {
                use image::ImageDecoder;
                matches!(
                    d.color_type(),
                    image::ColorType::L16 | image::ColorType::La16
                )
            }),
        _ => false,
    }
}

/// Of `candidates` (files of one folder), the one that holds view `view`'s `marker`
/// (e.g. `depth`): among those of the same view that `accept` takes, the first whose
/// name carries the marker, else the first.
pub fn file_of_view<'a>(
    candidates: &'a [std::path::PathBuf],
    view: &str,
    marker: &str,
    accept: impl Fn(&Path) -> bool,
) -> Option<&'a std::path::PathBuf> {
    let stem = |p: &Path| {
        p.file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
    };
    let same: Vec<&std::path::PathBuf> = candidates
        .iter()
        .filter(|p| view_of(&stem(p)) == view && accept(p))
        .collect();
    same.iter()
        .find(|p| is_marked(&stem(p), marker))
        .or(same.first())
        .copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_pair_the_datasets_names() {
        for (a, b) in [
            ("scene_03262_3498", "scene_03262_3498_depth"),
            ("area_1_office_1_rgb", "area_1_office_1_depth"),
            ("x_color", "x_depth"),
            ("0_color_0_Left_Down_0.0", "0_depth_0_Left_Down_0.0"),
            ("room_7", "room_7_layout"),
        ] {
            assert_eq!(view_of(a), view_of(b), "{a} / {b}");
        }
        assert_ne!(view_of("scene_1"), view_of("scene_10_depth"));
        // Only the last marker goes: a name may hold the word elsewhere.
        assert_eq!(view_of("depth_study_depth"), "depth_study");
        assert!(is_marked("a_Depth", "depth") && !is_marked("adepth", "depth"));
    }

    #[test]
    fn a_view_prefers_the_file_named_for_what_is_asked() {
        let files: Vec<std::path::PathBuf> = ["a.png", "a_depth.png", "b.exr", "c_rgb.png"]
            .iter()
            .map(|n| Path::new("/data").join(n))
            .collect();
        let any = |_: &Path| true;
        assert_eq!(file_of_view(&files, "a", "depth", any).unwrap(), &files[1]);
        assert_eq!(file_of_view(&files, "b", "depth", any).unwrap(), &files[2]);
        assert!(file_of_view(&files, "c", "depth", |p| p.ends_with("x")).is_none());
        assert!(file_of_view(&files, "d", "depth", any).is_none());
    }
}
