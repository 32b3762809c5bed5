//! The FMI master against known results: the Modelica Reference FMUs (built from source by
//! `laneplay-test-fmus`), FMI 2.0 and 3.0, stepped over their default experiments and compared
//! with the results the Reference FMUs publish; and the FMUs it must refuse, each refusal
//! saying what the FMU has and what to do.

use std::io::Write;
use std::path::{Path, PathBuf};

use laneplay::fmi::{Causality, FmiError, Fmu};
use laneplay_tests::scratch;

/// The published result of `model`: its header and rows.
fn reference(model: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(laneplay_test_fmus::reference_csv(model)).expect("reference csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(|s| s.trim().trim_matches('"').to_string())
        .collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|c| c.trim().parse::<f64>().expect("number"))
                .collect()
        })
        .collect();
    (header, rows)
}

/// Runs the FMU's default experiment as a co-simulation master does (communication points
/// start + k * stepSize), recording the reference's columns at every point.
fn run_default_experiment(fmu: &Fmu, columns: &[String]) -> Vec<Vec<f64>> {
    let experiment = fmu.description().default_experiment;
    let start = experiment.start_time.unwrap_or(0.0);
    let stop = experiment.stop_time.expect("a stop time");
    let h = experiment.step_size.expect("a step size");
    let outputs: Vec<u32> = columns[1..]
        .iter()
        .map(|name| {
            let v = fmu.variable(name).expect("a column is a variable");
            assert_eq!(v.causality, Causality::Output, "{name}");
            v.value_reference
        })
        .collect();
    let mut instance = fmu.instantiate("test").expect("instantiate");
    instance
        .initialize(start, Some(stop), experiment.tolerance)
        .expect("initialize");
    let steps = ((stop - start) / h).round() as u64;
    let mut rows = Vec::new();
    let mut values = vec![0.0; outputs.len()];
    for k in 0..=steps {
        let t = start + k as f64 * h;
        instance.get_f64(&outputs, &mut values).expect("outputs");
        let mut row = vec![t];
        row.extend_from_slice(&values);
        rows.push(row);
        if k < steps {
            instance.do_step(t, h).expect("step");
        }
    }
    rows
}

/// The Reference FMUs state no tolerance for their results. Their `_out.csv` is the FMU's own
/// fixed-step solution printed with 16 significant digits, so a master that steps as theirs
/// does matches it to the printing: 1e-12 relative, 1e-12 absolute.
const RTOL: f64 = 1e-12;
const ATOL: f64 = 1e-12;

fn check_against_reference(model: &str, version: u32) {
    let fmu = Fmu::open(&laneplay_test_fmus::path(model, version)).expect("open");
    let cs = fmu.description().co_simulation.as_ref().expect("co-simulation");
    assert_eq!(cs.model_identifier, model);
    let (header, want) = reference(model);
    let got = run_default_experiment(&fmu, &header);
    assert_eq!(got.len(), want.len(), "{model} FMI {version}: rows");
    let mut worst = (0.0f64, 0usize, 0usize);
    for (r, (g, w)) in got.iter().zip(&want).enumerate() {
        for (c, (a, b)) in g.iter().zip(w).enumerate() {
            let excess = (a - b).abs() - (ATOL + RTOL * b.abs());
            if excess > worst.0 {
                worst = (excess, r, c);
            }
        }
    }
    let (excess, r, c) = worst;
    assert!(
        excess <= 0.0,
        "{model} FMI {version}: {} at t = {} is {} against the reference's {}",
        header[c],
        want[r][0],
        got[r][c],
        want[r][c]
    );
}

#[test]
fn bouncing_ball_matches_its_reference_result_in_fmi_3() {
    check_against_reference("BouncingBall", 3);
}

#[test]
fn bouncing_ball_matches_its_reference_result_in_fmi_2() {
    check_against_reference("BouncingBall", 2);
}

#[test]
fn van_der_pol_matches_its_reference_result_in_fmi_3() {
    check_against_reference("VanDerPol", 3);
}

#[test]
fn van_der_pol_matches_its_reference_result_in_fmi_2() {
    check_against_reference("VanDerPol", 2);
}

#[test]
fn a_parameter_set_before_initialization_changes_the_run() {
    // BouncingBall's g: on the Moon the ball falls 1 m in 1.1 s, not 0.45 s.
    for version in [2, 3] {
        let fmu = Fmu::open(&laneplay_test_fmus::path("BouncingBall", version)).expect("open");
        let g = fmu.variable("g").unwrap().value_reference;
        let h = fmu.variable("h").unwrap().value_reference;
        let mut i = fmu.instantiate("moon").unwrap();
        i.set_f64(&[g], &[-1.62]).unwrap();
        i.initialize(0.0, Some(3.0), None).unwrap();
        for k in 0..50 {
            i.do_step(k as f64 * 0.01, 0.01).unwrap();
        }
        let mut height = [0.0];
        i.get_f64(&[h], &mut height).unwrap();
        // h = 1 - g t^2 / 2 at t = 0.5 s, to the FMU's Euler steps (1 ms).
        assert!(
            (height[0] - (1.0 - 1.62 * 0.25 / 2.0)).abs() < 2e-3,
            "FMI {version}: {}",
            height[0]
        );
    }
}

/// An .fmu holding `files` (name, bytes).
fn make_fmu(dir: &Path, name: &str, files: &[(&str, &[u8])]) -> PathBuf {
    let path = dir.join(name);
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    for (entry, bytes) in files {
        zip.start_file(*entry, zip::write::SimpleFileOptions::default())
            .unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
    path
}

fn description(interfaces: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?>\n<fmiModelDescription fmiVersion=\"3.0\" modelName=\"Car\" instantiationToken=\"{{t}}\">\n{interfaces}\n</fmiModelDescription>\n"
    )
}

fn refusal(path: &Path) -> String {
    Fmu::open(path).expect_err("refused").to_string()
}

#[test]
fn what_cannot_run_is_refused_saying_what_it_has() {
    let dir = scratch("fmi-refusals-made");
    let me_only = make_fmu(
        &dir,
        "me.fmu",
        &[(
            "modelDescription.xml",
            description("<ModelExchange modelIdentifier=\"Car\"/>").as_bytes(),
        )],
    );
    let e = refusal(&me_only);
    assert!(
        e.contains("it is not a co-simulation FMU; it has model exchange"),
        "{e}"
    );
    assert!(e.contains("help: export it for co-simulation"), "{e}");

    let windows = make_fmu(
        &dir,
        "win.fmu",
        &[
            (
                "modelDescription.xml",
                description("<CoSimulation modelIdentifier=\"Car\"/>").as_bytes(),
            ),
            ("binaries/x86_64-windows/Car.dll", b"MZ"),
        ],
    );
    let e = refusal(&windows);
    assert!(
        e.contains("no Linux x86-64 binary binaries/x86_64-linux/Car.so; it has binaries for x86_64-windows (binaries/x86_64-windows/Car.dll)"),
        "{e}"
    );

    let source_only = make_fmu(
        &dir,
        "src.fmu",
        &[
            (
                "modelDescription.xml",
                description("<CoSimulation modelIdentifier=\"Car\"/>").as_bytes(),
            ),
            ("sources/car.c", b"int x;"),
        ],
    );
    assert!(refusal(&source_only).contains("it has no binaries (a source-only FMU)"));

    let not_zip = dir.join("text.fmu");
    std::fs::write(&not_zip, "hello").unwrap();
    assert!(refusal(&not_zip).contains("not a zip archive"));

    let e = refusal(&dir.join("missing.fmu"));
    assert!(e.contains("missing.fmu: there is no such file"), "{e}");

    let no_description = make_fmu(&dir, "empty.fmu", &[("readme.txt", b"hi")]);
    assert!(refusal(&no_description).contains("there is no modelDescription.xml at the archive's root"));

    let broken = make_fmu(
        &dir,
        "broken.fmu",
        &[("modelDescription.xml", b"<fmiModelDescription fmiVersion=\"3.0\" modelName=\"Car\"\n instantiationToken=\"t\">\n<CoSimulation/>\n</fmiModelDescription>")],
    );
    let e = refusal(&broken);
    assert!(
        e.contains("broken.fmu!modelDescription.xml:3:1: <CoSimulation> has no `modelIdentifier` attribute"),
        "{e}"
    );

    let hostile = make_fmu(
        &dir,
        "hostile.fmu",
        &[
            (
                "modelDescription.xml",
                description("<CoSimulation modelIdentifier=\"Car\"/>").as_bytes(),
            ),
            ("binaries/x86_64-linux/Car.so", b"\x7fELF"),
            ("resources/../../escaped.txt", b"x"),
        ],
    );
    assert!(refusal(&hostile).contains("points outside the archive's folder"));

    let not_a_library = make_fmu(
        &dir,
        "fake.fmu",
        &[
            (
                "modelDescription.xml",
                description("<CoSimulation modelIdentifier=\"Car\"/>").as_bytes(),
            ),
            ("binaries/x86_64-linux/Car.so", b"not an ELF file"),
        ],
    );
    let e = refusal(&not_a_library);
    assert!(
        e.contains("the library binaries/x86_64-linux/Car.so cannot be loaded"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_refused_instantiation_carries_the_fmus_own_messages() {
    // The Reference FMU's binary with a description whose token is not the binary's.
    let dir = scratch("fmi-token");
    for version in [2, 3] {
        let built = laneplay_test_fmus::path("BouncingBall", version);
        let mut archive = zip::ZipArchive::new(std::fs::File::open(&built).unwrap()).unwrap();
        let mut read = |name: &str| {
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut archive.by_name(name).unwrap(), &mut bytes).unwrap();
            bytes
        };
        let xml = String::from_utf8(read("modelDescription.xml")).unwrap().replace(
            "{1AE5E10D-9521-4DE3-80B9-D0EAAA7D5AF1}",
            "{00000000-0000-0000-0000-000000000000}",
        );
        let platform = if version == 2 { "linux64" } else { "x86_64-linux" };
        let binary_name = format!("binaries/{platform}/BouncingBall.so");
        let binary = read(&binary_name);
        let fmu_path = make_fmu(
            &dir,
            &format!("wrong-token-{version}.fmu"),
            &[("modelDescription.xml", xml.as_bytes()), (&binary_name, &binary)],
        );
        let fmu = Fmu::open(&fmu_path).unwrap();
        let e = fmu.instantiate("ball").expect_err("wrong token");
        assert!(matches!(e, FmiError::Ended { .. }), "{e:?}");
        let shown = e.to_string();
        assert!(shown.contains("returned no instance"), "{shown}");
        let want = if version == 2 {
            "Wrong GUID."
        } else {
            "Wrong instantiationToken."
        };
        assert!(
            shown.contains(&format!("[Error] error: {want}")),
            "FMI {version}: {shown}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_fmu_is_identified_by_its_file() {
    let path = laneplay_test_fmus::path("VanDerPol", 3);
    let fmu = Fmu::open(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    use sha2::Digest;
    assert_eq!(fmu.sha256(), format!("{:x}", sha2::Sha256::digest(&bytes)));
    assert_eq!(fmu.description().token, "{BD403596-3166-4232-ABC2-132BDF73E644}");
    assert_eq!(fmu.description().fmi_version, "3.0");
    assert!(
        fmu.variable("nope")
            .unwrap_err()
            .to_string()
            .contains("its variables are time, x0, der(x0), x1, der(x1), mu")
    );
}

#[test]
fn the_vehicle_fmu_steps_as_the_built_in_model_does() {
    use laneplay::physics::dynamics;
    use laneplay::world::vehicle::{VehicleParams, VehicleState};
    // A car from 30 m/s weaving (the dynamic model), then braking through 2 m/s to rest (the
    // kinematic bicycle, and the at-rest clamp), steered the whole time.
    let fmu = Fmu::open(&laneplay_test_fmus::single_track()).expect("open");
    let vr = |name: &str| fmu.variable(name).unwrap().value_reference;
    let inputs = [vr("accel"), vr("steer")];
    let outputs = [
        "x",
        "y",
        "heading",
        "speed",
        "lateral_speed",
        "yaw_rate",
        "applied_accel",
    ]
    .map(vr);
    let mut car = fmu.instantiate("car").unwrap();
    let start = VehicleState {
        x_m: 100.0,
        y_m: -1.65,
        heading_rad: 0.01,
        speed_mps: 30.0,
        ..Default::default()
    };
    car.set_f64(
        &[vr("x0"), vr("y0"), vr("heading0"), vr("speed0")],
        &[start.x_m, start.y_m, start.heading_rad, start.speed_mps],
    )
    .unwrap();
    car.initialize(0.0, None, None).unwrap();
    let (p, dt) = (VehicleParams::default(), 0.01);
    let mut built_in = start;
    let mut got = [0.0; 7];
    let mut kinematic_steps = 0;
    for k in 0..2500 {
        let t = k as f64 * dt;
        let accel = if t < 10.0 { 0.5 * (0.3 * t).sin() } else { -6.0 };
        let steer = 0.02 * (0.8 * t).sin();
        if built_in.speed_mps < dynamics::KINEMATIC_BELOW_MPS {
            kinematic_steps += 1;
        }
        dynamics::integrate(&p, &mut built_in, accel, steer, dt);
        car.set_f64(&inputs, &[accel, steer]).unwrap();
        car.do_step(t, dt).unwrap();
        car.get_f64(&outputs, &mut got).unwrap();
        let want = [
            built_in.x_m,
            built_in.y_m,
            built_in.heading_rad,
            built_in.speed_mps,
            built_in.lateral_speed_mps,
            built_in.yaw_rate_radps,
            built_in.accel_mps2,
        ];
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() <= 1e-9,
                "step {k}, {}: FMU {g}, built-in {w}",
                [
                    "x",
                    "y",
                    "heading",
                    "speed",
                    "lateral_speed",
                    "yaw_rate",
                    "applied_accel"
                ][i]
            );
        }
    }
    assert!(
        kinematic_steps > 100,
        "the run reached the kinematic model ({kinematic_steps} steps)"
    );
    assert_eq!(built_in.speed_mps, 0.0, "and came to rest");
}
