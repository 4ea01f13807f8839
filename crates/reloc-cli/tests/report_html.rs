//! `report.html` opened in headless Chromium (Debian's package, `/usr/bin/chromium`; `.ci/run`
//! installs it): the page renders (a screenshot that is not blank), its tables are there and the
//! sorting script ran (every table gets the class `sortable`), and it needs no network (every
//! figure is embedded). Skips with a message where Chromium is not installed.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may panic

mod common;

use std::path::Path;
use std::process::Command;

use common::reloc;

fn chromium() -> Option<&'static str> {
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .into_iter()
        .find(|p| Path::new(p).is_file())
}

fn headless(browser: &str, profile: &Path, extra: &[&str], page: &Path) -> std::process::Output {
    Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap()
}

#[test]
fn report_html_renders_in_headless_chromium() {
    let Some(browser) = chromium() else {
        println!("SKIP report_html_renders_in_headless_chromium: no /usr/bin/chromium (apt-get install chromium)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("world");
    reloc(&[
        "world",
        "generate",
        "--preset",
        "room",
        "--size",
        "64x48",
        "--frames",
        "24,8",
        "--out",
        w.to_str().unwrap(),
    ]);
    let out = dir.path().join("run");
    reloc(&[
        "run",
        "--dataset",
        w.to_str().unwrap(),
        "--quick",
        "--offline",
        "--preset",
        "cpu-scratch",
        "--short-side",
        "48",
        "--out",
        out.to_str().unwrap(),
    ]);
    let page = out.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(!html.contains("src=\"results/") && html.contains("data:image/png;base64,"));
    // The DOM after the script ran.
    let dom = headless(browser, &dir.path().join("p1"), &["--dump-dom"], &page);
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.matches("<table class=\"sortable\">").count() >= 3,
        "{dom:.2000}"
    );
    assert!(
        dom.contains("Out-of-Distribution"),
        "the results table is there"
    );
    // A screenshot that is not blank.
    let png = dir.path().join("shot.png");
    let shot = headless(
        browser,
        &dir.path().join("p2"),
        &[
            &format!("--screenshot={}", png.display()),
            "--window-size=1280,2400",
        ],
        &page,
    );
    assert!(png.is_file(), "{}", String::from_utf8_lossy(&shot.stderr));
    let img = image::open(&png).unwrap().to_rgb8();
    let first = *img.get_pixel(0, 0);
    let differing = img.pixels().filter(|p| **p != first).count();
    assert!(
        differing > (img.width() * img.height()) as usize / 50,
        "blank screenshot: {differing} pixels differ from the background"
    );
}
