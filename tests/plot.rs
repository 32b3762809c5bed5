//! `laneplay plot` on the demo's log: a PNG of the requested size and an SVG naming the
//! vehicles and the near-crash threshold; and every bad input gets one message and exit 1.

use laneplay_tests::*;
use std::path::Path;

/// The demo's log, written into `dir`.
fn demo_log(dir: &Path) {
    let out = laneplay(dir, &["run", "-o", "demo.mcap"]);
    assert!(out.status.success(), "run failed: {}", stderr(&out));
}

fn plot_ok(dir: &Path, args: &[&str]) -> String {
    let out = laneplay(dir, args);
    assert!(out.status.success(), "{args:?} failed: {}", stderr(&out));
    stdout(&out)
}

/// Width and height from the IHDR chunk, which a PNG must have first, after the signature.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert!(bytes.len() > 33, "{} bytes is too short for a PNG", bytes.len());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR", "first chunk");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// The contents of an SVG's `<text>` elements, trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

#[test]
fn demo_log_plots_to_png_and_svg() {
    let dir = scratch("plot");
    demo_log(&dir);

    let said = plot_ok(&dir, &["plot", "demo.mcap", "-o", "fig.png"]);
    assert!(said.contains("fig.png") && said.contains("v1, v2"), "{said}");
    let png = std::fs::read(dir.join("fig.png")).expect("fig.png written");
    assert_eq!(png_size(&png), (1000, 900), "the default size");

    plot_ok(
        &dir,
        &[
            "plot",
            "demo.mcap",
            "-o",
            "small.png",
            "--width",
            "640",
            "--height",
            "480",
        ],
    );
    let png = std::fs::read(dir.join("small.png")).expect("small.png written");
    assert_eq!(png_size(&png), (640, 480));

    plot_ok(&dir, &["plot", "demo.mcap", "-o", "fig.svg"]);
    let svg = std::fs::read_to_string(dir.join("fig.svg")).expect("fig.svg written");
    assert!(svg.starts_with("<svg"), "{}", &svg[..svg.len().min(200)]);
    assert!(svg.contains("width=\"1000\"") && svg.contains("height=\"900\""));
    let texts = svg_texts(&svg);
    for text in [
        "demo",
        "v1",
        "v2",
        "near-crash",
        "I_col = 0.5",
        "speed (km/h)",
        "time t (s)",
    ] {
        assert!(
            texts.iter().any(|t| t == text),
            "the SVG lacks the text `{text}`: {texts:?}"
        );
    }
    assert!(
        texts
            .iter()
            .any(|t| t.starts_with("lateral position") && t.contains("(m)"))
    );
    assert!(!texts.iter().any(|t| t == "p1"), "props are left out by default");

    plot_ok(&dir, &["plot", "demo.mcap", "-o", "all.svg", "--all"]);
    let texts = svg_texts(&std::fs::read_to_string(dir.join("all.svg")).unwrap());
    for id in ["v1", "v2", "p1", "p2", "p3"] {
        assert!(texts.iter().any(|t| t == id), "--all: the SVG lacks `{id}`");
    }

    plot_ok(
        &dir,
        &["plot", "demo.mcap", "-o", "some.svg", "--vehicles", "v2,p3"],
    );
    let texts = svg_texts(&std::fs::read_to_string(dir.join("some.svg")).unwrap());
    assert!(texts.iter().any(|t| t == "v2") && texts.iter().any(|t| t == "p3"));
    assert!(!texts.iter().any(|t| t == "v1"), "--vehicles v2,p3 drew v1");

    // A missing output folder is made, as `laneplay run -o` does.
    plot_ok(&dir, &["plot", "demo.mcap", "-o", "figs/new/fig.png"]);
    assert!(dir.join("figs/new/fig.png").is_file());
}

/// An MCAP file with one protobuf topic that is not `/laneplay/vehicles`.
fn write_other_log(path: &Path) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().create(file).unwrap();
    let schema = w
        .add_schema(
            "laneplay.Event",
            "protobuf",
            laneplay::log::schema::DESCRIPTOR_SET,
        )
        .unwrap();
    let channel = w
        .add_channel(schema, "/laneplay/events", "protobuf", &Default::default())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        &[],
    )
    .unwrap();
    w.finish().unwrap();
}

#[test]
fn bad_inputs_get_one_message_and_exit_1() {
    let dir = scratch("plot-bad");
    demo_log(&dir);

    expect_one_error(
        &dir,
        &["plot", "nope.mcap", "-o", "fig.png"],
        &["cannot read nope.mcap", "No such file"],
    );

    std::fs::write(dir.join("text.mcap"), "not a log\n").unwrap();
    expect_one_error(
        &dir,
        &["plot", "text.mcap", "-o", "fig.png"],
        &["text.mcap is not an MCAP file", "MCAP magic", "laneplay run"],
    );

    let bytes = std::fs::read(dir.join("demo.mcap")).unwrap();
    std::fs::write(dir.join("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    expect_one_error(
        &dir,
        &["plot", "cut.mcap", "-o", "fig.png"],
        &[
            "cut.mcap is not a complete MCAP file",
            "laneplay recover cut.mcap",
        ],
    );

    write_other_log(&dir.join("other.mcap"));
    expect_one_error(
        &dir,
        &["plot", "other.mcap", "-o", "fig.png"],
        &["other.mcap has no /laneplay/vehicles topic", "/laneplay/events"],
    );

    expect_one_error(
        &dir,
        &["plot", "demo.mcap", "-o", "fig.png", "--vehicles", "v1,v9"],
        &[
            "`v9` is not in the log",
            "v1, v2, a1, c1, i1, i2, p1 (prop), p2 (prop), p3 (prop)",
        ],
    );

    expect_one_error(
        &dir,
        &["plot", "demo.mcap", "-o", "fig.jpg"],
        &["fig.jpg", ".png or .svg"],
    );
    expect_one_error(&dir, &["plot", "demo.mcap", "-o", "fig"], &[".png or .svg"]);

    // Under a file, which no folder can be made in (permission bits would not stop root).
    expect_one_error(
        &dir,
        &["plot", "demo.mcap", "-o", "demo.mcap/fig.png"],
        &["cannot write demo.mcap/fig.png: demo.mcap is a file, not a folder"],
    );
    std::fs::create_dir_all(dir.join("taken.svg")).unwrap();
    expect_one_error(
        &dir,
        &["plot", "demo.mcap", "-o", "taken.svg"],
        &["cannot write taken.svg", "folder"],
    );

    assert!(!dir.join("fig.png").exists(), "no figure from a failed plot");
}

#[test]
fn a_road_of_props_needs_all_or_vehicles() {
    let dir = scratch("plot-props");
    let scenario = scenario_with(
        1.0,
        "[[prop]]\nid = \"truck\"\nlane = 1\nx = 50.0\nspeed = 20.0\n",
    );
    std::fs::write(dir.join("props.toml"), scenario).unwrap();
    let out = laneplay(&dir, &["run", "props.toml", "-o", "props.mcap"]);
    assert!(out.status.success(), "run failed: {}", stderr(&out));
    expect_one_error(
        &dir,
        &["plot", "props.mcap", "-o", "fig.png"],
        &["no plugin-driven vehicles", "truck (prop)", "--all"],
    );
    plot_ok(&dir, &["plot", "props.mcap", "-o", "fig.png", "--all"]);
    assert!(dir.join("fig.png").is_file());
}
