//! Writes a synthetic JPEG of any size, to measure what predicting a phone-sized photo costs:
//!   cargo run --release --example make_photo -- OUT.jpg 8000 6000
//!   /usr/bin/time -v target/release/bayesdepth predict OUT.jpg --passes 2 --out /tmp/o
//! (the "Maximum resident set size" line is the peak host memory).

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, out, w, h] = args.as_slice() else {
        return Err("usage: make_photo OUT.jpg WIDTH HEIGHT".into());
    };
    let (w, h): (u32, u32) = (w.parse()?, h.parse()?);
    let photo = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([
            (x / 40 % 256) as u8,
            (y / 30 % 256) as u8,
            ((x + y) / 70 % 256) as u8,
        ])
    });
    photo.save(out)?;
    println!("wrote {out} ({w}x{h})");
    Ok(())
}
