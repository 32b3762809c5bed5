//! The SDK seen from the host: a model exported with `export_plugin!` is called only through
//! the descriptor's function pointers, as the engine calls it, with well-formed and with
//! hostile inputs.

use std::ffi::{CStr, c_char, c_void};
use std::mem::size_of;
use std::ptr;

use laneplay_abi::sdk::{DECISION_V1_0_SIZE, OBSERVATION_V1_0_SIZE};
use laneplay_abi::{
    CreateContext, DriverModel, LP_ABI_MAJOR, LP_ABI_MINOR, LP_LONG_SPEED, LP_STATUS_ERROR, LP_STATUS_OK,
    LpBatchIn, LpBatchOut, LpCreateInfo, LpDecision, LpErrorBuf, LpObservation, LpPluginV1, LpStatus, Tick,
};

/// Does what its config says, so one exported model can exercise every path (the entry
/// symbol has a fixed name, so a test binary can export only one).
struct Probe {
    mode: String,
    message: String,
}

#[derive(serde::Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
struct ProbeConfig {
    /// "ok", "err" or "panic" in decide; "panic_in_drop" in destroy
    mode: String,
    /// "err" or "panic" in create
    create: String,
    message: String,
}

impl DriverModel for Probe {
    fn create(ctx: &CreateContext) -> Result<Self, String> {
        let c: ProbeConfig = ctx.config()?;
        match c.create.as_str() {
            "err" => return Err(c.message),
            "panic" => panic!("{}", c.message),
            _ => {}
        }
        // The create info must arrive intact.
        assert_eq!((ctx.seed, ctx.lane_count), (42, 3));
        assert_eq!(ctx.lane_width_m, 3.3);
        Ok(Probe {
            mode: c.mode,
            message: c.message,
        })
    }

    fn decide(
        &mut self,
        tick: &Tick,
        observations: &[LpObservation],
        decisions: &mut [LpDecision],
    ) -> Result<(), String> {
        match self.mode.as_str() {
            "err" => return Err(self.message.clone()),
            "panic" => panic!("{}", self.message),
            _ => {}
        }
        for (o, d) in observations.iter().zip(decisions) {
            // Checked by the host side below: the SDK's presets arrive untouched.
            d.long_mode = LP_LONG_SPEED;
            d.long_value = o.speed_mps + 1.0;
            d.lane_change_duration_s = tick.t_s + tick.step as f64;
        }
        Ok(())
    }
}

impl Drop for Probe {
    fn drop(&mut self) {
        if self.mode == "panic_in_drop" {
            panic!("{}", self.message);
        }
    }
}

laneplay_abi::export_plugin!(
    Probe,
    id = "org.laneplay.test.probe",
    version = env!("CARGO_PKG_VERSION"),
    description = "test model",
);

fn plugin() -> &'static LpPluginV1 {
    // SAFETY: the entry returns a pointer to a static.
    unsafe { &*laneplay_plugin_entry_v1() }
}

/// A host-owned error buffer with sentinel bytes, to see exactly what the plugin wrote.
struct ErrBuf {
    bytes: Vec<u8>,
    raw: LpErrorBuf,
}

impl ErrBuf {
    fn new(capacity: usize) -> Box<ErrBuf> {
        let mut b = Box::new(ErrBuf {
            bytes: vec![0xAA; capacity + 4],
            raw: LpErrorBuf {
                message: ptr::null_mut(),
                capacity: capacity as u32,
                _pad: 0,
            },
        });
        b.raw.message = b.bytes.as_mut_ptr().cast::<c_char>();
        b
    }

    fn message(&self) -> &str {
        let cstr = CStr::from_bytes_until_nul(&self.bytes).expect("NUL-terminated");
        cstr.to_str().expect("valid UTF-8")
    }
}

fn create(config: &str) -> (LpStatus, *mut c_void, Box<ErrBuf>) {
    let info = LpCreateInfo {
        struct_size: size_of::<LpCreateInfo>() as u32,
        lane_count: 3,
        config_json: config.as_ptr().cast(),
        config_len: config.len() as u64,
        seed: 42,
        decision_period_s: 0.1,
        lane_width_m: 3.3,
        physics_dt_s: 0.01,
    };
    let mut err = ErrBuf::new(256);
    let mut instance = ptr::dangling_mut::<c_void>();
    // SAFETY: valid pointers for the call.
    let status = unsafe { (plugin().create.unwrap())(&info, &mut instance, &mut err.raw) };
    (status, instance, err)
}

fn destroy(instance: *mut c_void) {
    // SAFETY: made by create, destroyed once.
    unsafe { (plugin().destroy.unwrap())(instance) };
}

fn observation(vehicle_id: u64, lane: u32, speed_mps: f64) -> LpObservation {
    LpObservation {
        struct_size: size_of::<LpObservation>() as u32,
        vehicle_id,
        lane,
        target_lane: lane,
        lane_count: 3,
        speed_mps,
        desired_speed_mps: 30.0,
        ..Default::default()
    }
}

/// Host-side arrays with an arbitrary stride, laid out byte by byte as a C host would.
struct Strided {
    bytes: Vec<u64>, // u64 for 8-byte alignment
    stride: usize,
}

impl Strided {
    fn new<T: Copy>(items: &[T], stride: usize, filler: u8) -> Strided {
        assert!(stride >= size_of::<T>() && stride % 8 == 0);
        let mut bytes = vec![0u64; (items.len() * stride).div_ceil(8)];
        let base = bytes.as_mut_ptr().cast::<u8>();
        for (i, item) in items.iter().enumerate() {
            // SAFETY: element i fits in the buffer; T is plain data.
            unsafe {
                ptr::write_bytes(base.add(i * stride), filler, stride);
                ptr::copy_nonoverlapping(
                    ptr::from_ref(item).cast::<u8>(),
                    base.add(i * stride),
                    size_of::<T>(),
                );
            }
        }
        Strided { bytes, stride }
    }

    fn get<T: Copy>(&self, i: usize) -> T {
        // SAFETY: element i is in the buffer; read_unaligned needs no alignment.
        unsafe {
            self.bytes
                .as_ptr()
                .cast::<u8>()
                .add(i * self.stride)
                .cast::<T>()
                .read_unaligned()
        }
    }

    fn tail(&self, i: usize, size: usize) -> &[u8] {
        let all = self.bytes.as_ptr().cast::<u8>();
        // SAFETY: inside the buffer.
        unsafe { std::slice::from_raw_parts(all.add(i * self.stride + size), self.stride - size) }
    }
}

fn decide_strided(
    instance: *mut c_void,
    observations: &Strided,
    decisions: &mut Strided,
    count: u32,
    err: &mut ErrBuf,
) -> LpStatus {
    let input = LpBatchIn {
        struct_size: size_of::<LpBatchIn>() as u32,
        count,
        step: 7,
        t_s: 0.5,
        observations: observations.bytes.as_ptr().cast(),
        observation_stride: observations.stride as u32,
        _pad: 0,
        flags: 0,
        _pad2: 0,
    };
    let mut output = LpBatchOut {
        struct_size: size_of::<LpBatchOut>() as u32,
        count,
        decisions: decisions.bytes.as_mut_ptr().cast(),
        decision_stride: decisions.stride as u32,
        _pad: 0,
        host_ctx: std::ptr::null_mut(),
        emit_trace: None,
        vehicle_name: None,
        warn: None,
    };
    // SAFETY: valid pointers for the call.
    unsafe { (plugin().decide.unwrap())(instance, &input, &mut output, &mut err.raw) }
}

fn two_observations() -> [LpObservation; 2] {
    [observation(11, 2, 20.0), observation(12, 3, 25.0)]
}

fn decide_with_strides(obs_stride: usize, dec_stride: usize) {
    let (status, instance, _) = create(r#"{"mode": "ok"}"#);
    assert_eq!(status, LP_STATUS_OK);
    let obs = Strided::new(&two_observations(), obs_stride, 0x5A);
    // A careless host: decisions all zero, no presets. Bytes past our struct hold 0xEE, which
    // a plugin that knows only v1.0 must leave alone.
    let mut dec = Strided::new(&[LpDecision::default(); 2], dec_stride, 0xEE);
    let mut err = ErrBuf::new(256);
    let status = decide_strided(instance, &obs, &mut dec, 2, &mut err);
    assert_eq!(status, LP_STATUS_OK, "{}", err.message());
    for (i, o) in two_observations().iter().enumerate() {
        let d: LpDecision = dec.get(i);
        assert_eq!(d.struct_size as usize, size_of::<LpDecision>());
        assert_eq!(d.vehicle_id, o.vehicle_id);
        assert_eq!(d.target_lane, o.lane, "preset to the current lane");
        assert_eq!(d.long_mode, LP_LONG_SPEED);
        assert_eq!(d.long_value, o.speed_mps + 1.0);
        assert_eq!(d.lane_change_duration_s, 7.5, "tick reaches the model");
        let tail = dec.tail(i, size_of::<LpDecision>());
        assert!(tail.iter().all(|&b| b == 0xEE), "wrote past the struct");
    }
    destroy(instance);
}

#[test]
fn descriptor_carries_versions_and_strings() {
    let p = plugin();
    assert_eq!(p.struct_size as usize, size_of::<LpPluginV1>());
    assert_eq!((p.abi_major, p.abi_minor), (LP_ABI_MAJOR, LP_ABI_MINOR));
    // SAFETY: static NUL-terminated strings.
    let s = |p: *const c_char| unsafe { CStr::from_ptr(p) }.to_str().unwrap();
    assert_eq!(s(p.plugin_id), "org.laneplay.test.probe");
    assert_eq!(s(p.plugin_version), env!("CARGO_PKG_VERSION"));
    assert_eq!(s(p.description), "test model");
    assert!(p.create.is_some() && p.decide.is_some() && p.destroy.is_some());
}

#[test]
fn decide_in_place_fills_presets_and_outputs() {
    decide_with_strides(size_of::<LpObservation>(), size_of::<LpDecision>());
}

#[test]
fn decide_with_strides_larger_than_the_structs() {
    decide_with_strides(size_of::<LpObservation>() + 64, size_of::<LpDecision>() + 24);
}

#[test]
fn host_presets_are_kept() {
    let (_, instance, _) = create("{}");
    let obs = Strided::new(&two_observations(), size_of::<LpObservation>(), 0);
    let preset = LpDecision {
        struct_size: 48, // a newer host's size
        target_lane: 1,
        vehicle_id: 99,
        ..Default::default()
    };
    let mut dec = Strided::new(&[preset; 2], 48, 0);
    let mut err = ErrBuf::new(64);
    assert_eq!(
        decide_strided(instance, &obs, &mut dec, 2, &mut err),
        LP_STATUS_OK
    );
    let d: LpDecision = dec.get(1);
    assert_eq!((d.struct_size, d.target_lane, d.vehicle_id), (48, 1, 99));
    destroy(instance);
}

#[test]
fn empty_batch_with_null_arrays_is_fine() {
    let (_, instance, _) = create("");
    let input = LpBatchIn {
        struct_size: size_of::<LpBatchIn>() as u32,
        count: 0,
        step: 0,
        t_s: 0.0,
        observations: ptr::null(),
        observation_stride: 0,
        _pad: 0,
        flags: 0,
        _pad2: 0,
    };
    let mut output = LpBatchOut {
        struct_size: size_of::<LpBatchOut>() as u32,
        count: 0,
        decisions: ptr::null_mut(),
        decision_stride: 0,
        _pad: 0,
        host_ctx: std::ptr::null_mut(),
        emit_trace: None,
        vehicle_name: None,
        warn: None,
    };
    let mut err = ErrBuf::new(64);
    // SAFETY: valid pointers.
    let status = unsafe { (plugin().decide.unwrap())(instance, &input, &mut output, &mut err.raw) };
    assert_eq!(status, LP_STATUS_OK);
    destroy(instance);
}

#[test]
fn create_error_names_the_config_key() {
    let (status, instance, err) = create(r#"{"mode": "ok", "mdoe": 1}"#);
    assert_eq!(status, LP_STATUS_ERROR);
    assert!(instance.is_null(), "no instance on failure");
    assert!(
        err.message().contains("unknown field `mdoe`"),
        "{}",
        err.message()
    );

    let (status, _, err) = create(r#"{"create": "err", "message": "lane_count must be 3"}"#);
    assert_eq!(status, LP_STATUS_ERROR);
    assert_eq!(err.message(), "lane_count must be 3");
}

#[test]
fn create_panic_becomes_an_error() {
    let (status, instance, err) = create(r#"{"create": "panic", "message": "no config for you"}"#);
    assert_eq!(status, LP_STATUS_ERROR);
    assert!(instance.is_null());
    assert_eq!(err.message(), "plugin panicked: no config for you");
}

#[test]
fn decide_panic_becomes_an_error_and_poisons_the_instance() {
    let (status, instance, _) = create(r#"{"mode": "panic", "message": "index out of range"}"#);
    assert_eq!(status, LP_STATUS_OK);
    let obs = Strided::new(&two_observations(), size_of::<LpObservation>(), 0);
    let mut dec = Strided::new(&[LpDecision::default(); 2], size_of::<LpDecision>(), 0);
    let mut err = ErrBuf::new(256);
    assert_eq!(
        decide_strided(instance, &obs, &mut dec, 2, &mut err),
        LP_STATUS_ERROR
    );
    assert_eq!(err.message(), "plugin panicked: index out of range");

    let mut err = ErrBuf::new(256);
    assert_eq!(
        decide_strided(instance, &obs, &mut dec, 2, &mut err),
        LP_STATUS_ERROR
    );
    assert!(err.message().contains("panicked earlier"), "{}", err.message());
    destroy(instance);
}

#[test]
fn errors_are_truncated_at_a_char_boundary() {
    // "abcd" (4 bytes) + "é" (2) = 6 bytes fit in capacity 8 (7 + NUL); "€" (3) would not.
    let (status, instance, _) = create(r#"{"mode": "err", "message": "abcdé€😀 and more"}"#);
    assert_eq!(status, LP_STATUS_OK);
    let obs = Strided::new(&two_observations(), size_of::<LpObservation>(), 0);
    let mut dec = Strided::new(&[LpDecision::default(); 2], size_of::<LpDecision>(), 0);
    let mut err = ErrBuf::new(8);
    assert_eq!(
        decide_strided(instance, &obs, &mut dec, 2, &mut err),
        LP_STATUS_ERROR
    );
    assert_eq!(err.message(), "abcdé");
    assert_eq!(err.bytes[6], 0, "NUL right after the message");
    assert!(err.bytes[8..].iter().all(|&b| b == 0xAA), "wrote past capacity");

    // capacity 1 holds only the NUL; capacity 0 and a null buffer are left alone.
    for capacity in [1, 0] {
        let mut err = ErrBuf::new(capacity);
        assert_eq!(
            decide_strided(instance, &obs, &mut dec, 2, &mut err),
            LP_STATUS_ERROR
        );
        let expected: &[u8] = if capacity == 1 { &[0, 0xAA] } else { &[0xAA, 0xAA] };
        assert_eq!(&err.bytes[..2], expected);
    }
    let mut err = ErrBuf::new(8);
    err.raw.message = ptr::null_mut();
    assert_eq!(
        decide_strided(instance, &obs, &mut dec, 2, &mut err),
        LP_STATUS_ERROR
    );
    destroy(instance);
}

#[test]
fn bad_host_input_is_an_error_not_a_crash() {
    let decide = plugin().decide.unwrap();
    let create_fn = plugin().create.unwrap();
    let (_, instance, _) = create("{}");
    let obs = two_observations();
    let mut dec = [LpDecision::default(); 2];
    let good_in = LpBatchIn {
        struct_size: size_of::<LpBatchIn>() as u32,
        count: 2,
        step: 0,
        t_s: 0.0,
        observations: obs.as_ptr(),
        observation_stride: size_of::<LpObservation>() as u32,
        _pad: 0,
        flags: 0,
        _pad2: 0,
    };
    let good_out = || LpBatchOut {
        struct_size: size_of::<LpBatchOut>() as u32,
        count: 2,
        decisions: ptr::null_mut(),
        decision_stride: size_of::<LpDecision>() as u32,
        _pad: 0,
        host_ctx: std::ptr::null_mut(),
        emit_trace: None,
        vehicle_name: None,
        warn: None,
    };

    let expect_error = |status: LpStatus, err: &ErrBuf, needle: &str| {
        assert_eq!(status, LP_STATUS_ERROR, "expected an error about {needle}");
        assert!(
            err.message().contains(needle),
            "{:?} lacks {needle:?}",
            err.message()
        );
    };

    // SAFETY (all calls below): every pointer is null or valid; the SDK must check the rest.
    unsafe {
        let mut err = ErrBuf::new(256);
        let mut out = good_out();
        out.decisions = dec.as_mut_ptr();
        let status = decide(ptr::null_mut(), &good_in, &mut out, &mut err.raw);
        expect_error(status, &err, "instance is null");

        let status = decide(instance, ptr::null(), &mut out, &mut err.raw);
        expect_error(status, &err, "batch_in is null");

        let status = decide(instance, &good_in, ptr::null_mut(), &mut err.raw);
        expect_error(status, &err, "batch_out is null");

        let mut no_array = good_out();
        let status = decide(instance, &good_in, &mut no_array, &mut err.raw);
        expect_error(status, &err, "decisions is null but count is 2");

        let mut bad_in = good_in;
        bad_in.observations = ptr::null();
        let status = decide(instance, &bad_in, &mut out, &mut err.raw);
        expect_error(status, &err, "observations is null but count is 2");

        let mut bad_in = good_in;
        bad_in.observation_stride = OBSERVATION_V1_0_SIZE as u32 - 8;
        let status = decide(instance, &bad_in, &mut out, &mut err.raw);
        expect_error(status, &err, "observations stride is 576");

        let mut short = good_out();
        short.decisions = dec.as_mut_ptr();
        short.decision_stride = DECISION_V1_0_SIZE as u32 - 8;
        let status = decide(instance, &good_in, &mut short, &mut err.raw);
        expect_error(status, &err, "decisions stride is 32");

        let mut bad_in = good_in;
        bad_in.count = 1;
        let status = decide(instance, &bad_in, &mut out, &mut err.raw);
        expect_error(status, &err, "batch_out.count 2 differs from batch_in.count 1");

        let mut bad_in = good_in;
        bad_in.struct_size = 0;
        let status = decide(instance, &bad_in, &mut out, &mut err.raw);
        expect_error(status, &err, "batch_in.struct_size is 0");

        // A null error buffer still gets the status.
        let status = decide(ptr::null_mut(), &good_in, &mut out, ptr::null_mut());
        assert_eq!(status, LP_STATUS_ERROR);

        let mut instance_out = ptr::null_mut();
        let status = create_fn(ptr::null(), &mut instance_out, &mut err.raw);
        expect_error(status, &err, "create_info is null");

        let info = LpCreateInfo {
            struct_size: size_of::<LpCreateInfo>() as u32,
            lane_count: 3,
            config_json: ptr::null(),
            config_len: 5,
            seed: 42,
            decision_period_s: 0.1,
            lane_width_m: 3.3,
            physics_dt_s: 0.01,
        };
        let status = create_fn(&info, &mut instance_out, &mut err.raw);
        expect_error(status, &err, "config_json is null");
        let status = create_fn(&info, ptr::null_mut(), &mut err.raw);
        expect_error(status, &err, "out_instance is null");

        let bytes = b"{\"mode\": \"\xff\"}";
        let info = LpCreateInfo {
            config_json: bytes.as_ptr().cast(),
            config_len: bytes.len() as u64,
            ..info
        };
        let status = create_fn(&info, &mut instance_out, &mut err.raw);
        expect_error(status, &err, "not valid UTF-8");

        (plugin().destroy.unwrap())(ptr::null_mut());
    }
    destroy(instance);
}

#[test]
fn a_panic_in_destroy_is_contained() {
    let (status, instance, _) = create(r#"{"mode": "panic_in_drop", "message": "drop"}"#);
    assert_eq!(status, LP_STATUS_OK);
    destroy(instance); // must return, not abort the process
}
