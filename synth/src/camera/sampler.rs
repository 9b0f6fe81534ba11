//! How the exposure loop reads the floor: through the tile cache, or through a view of its
//! tiles when the whole footprint is cached (the same bits either way).

use crate::floor::{BayerPlanes, RowRays, TexelAffine, TileCache, TileView};

/// Bilinear floor sampling, through the cache or through a view of it (same bits).
pub(super) trait Sampler {
    fn channel(&mut self, p: [f64; 2], c: usize) -> f32;
    fn rgb(&mut self, p: [f64; 2]) -> [f32; 3];

    /// Adds one sample to each photosite of (a stretch of) a raw row through an affine ray →
    /// texel map: the row's Bayer channels (R/G on even rows, G/B on odd ones, `odd_row`) at
    /// the even and odd photosites, whose rays and sums come split by parity. `frame` is the
    /// texel origin and span of the frame's footprint ([`TileCache::view_frame`]).
    #[allow(clippy::too_many_arguments)]
    fn add_bayer_row_affine(
        &mut self,
        rays: RowRays,
        acc_even: &mut [f32],
        acc_odd: &mut [f32],
        map: &TexelAffine,
        frame: ([i64; 2], [f32; 2]),
        odd_row: bool,
    );

    /// Starts loading what [`Self::add_bayer_row_affine`] will read for these rays through `map`
    /// (a hint: it changes no result; nothing through the cache).
    fn prefetch_bayer_row_affine(&self, _rays: RowRays, _map: &TexelAffine, _odd_row: bool) {}
}

impl Sampler for TileCache {
    #[inline(always)]
    fn channel(&mut self, p: [f64; 2], c: usize) -> f32 {
        self.sample_channel(p, c)
    }

    #[inline(always)]
    fn rgb(&mut self, p: [f64; 2]) -> [f32; 3] {
        self.sample_rgb(p)
    }

    fn add_bayer_row_affine(
        &mut self,
        rays: RowRays,
        acc_even: &mut [f32],
        acc_odd: &mut [f32],
        map: &TexelAffine,
        frame: ([i64; 2], [f32; 2]),
        odd_row: bool,
    ) {
        let (c_even, c_odd) = bayer_row_channels(odd_row);
        TileCache::add_bayer_row_affine(self, rays, acc_even, acc_odd, map, frame, c_even, c_odd);
    }
}

/// A [`TileView`] with its Bayer planes for both row parities.
pub(super) struct ViewSampler<'a> {
    view: TileView<'a>,
    planes: [BayerPlanes<'a>; 2],
}

impl<'a> ViewSampler<'a> {
    pub(super) fn new(view: TileView<'a>) -> Self {
        let planes = [false, true].map(|odd| {
            let (c_even, c_odd) = bayer_row_channels(odd);
            view.bayer_planes(c_even, c_odd)
        });
        Self { view, planes }
    }
}

/// The channels of the even and the odd photosites of a Bayer row (RGGB).
pub(super) fn bayer_row_channels(odd_row: bool) -> (usize, usize) {
    if odd_row { (1, 2) } else { (0, 1) }
}

impl Sampler for ViewSampler<'_> {
    #[inline(always)]
    fn channel(&mut self, p: [f64; 2], c: usize) -> f32 {
        self.view.sample_channel(p, c)
    }

    #[inline(always)]
    fn rgb(&mut self, p: [f64; 2]) -> [f32; 3] {
        self.view.sample_rgb(p)
    }

    #[inline(always)]
    fn add_bayer_row_affine(
        &mut self,
        rays: RowRays,
        acc_even: &mut [f32],
        acc_odd: &mut [f32],
        map: &TexelAffine,
        frame: ([i64; 2], [f32; 2]),
        odd_row: bool,
    ) {
        debug_assert_eq!(frame, (self.view.origin(), self.view.span()));
        self.view.add_bayer_row_affine(rays, acc_even, acc_odd, map, &self.planes[usize::from(odd_row)]);
    }

    #[inline(always)]
    fn prefetch_bayer_row_affine(&self, rays: RowRays, map: &TexelAffine, odd_row: bool) {
        self.view.prefetch_bayer_row_affine(rays, map, &self.planes[usize::from(odd_row)]);
    }
}

/// The texel grid the affine inner loop addresses: texel size and the footprint's texel origin
/// and span ([`TileCache::view_frame`]).
pub(super) struct Texels {
    pub(super) m_per_px: f64,
    pub(super) frame: ([i64; 2], [f32; 2]),
}
