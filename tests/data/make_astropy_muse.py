# Builds tests/data/astropy-muse-like.fits.gz with astropy: a small MUSE-style cube with the
# header features real MUSE products have (HIERARCH ESO cards, CONTINUE long strings, an
# unsigned 16-bit DQ stored with BZERO = 32768, a binary table between the images, NaN edges).
import numpy as np
from astropy.io import fits
nx, ny, nw = 5, 4, 30
k = np.arange(nw)[:, None, None]; y = np.arange(ny)[None, :, None]; x = np.arange(nx)[None, None, :]
data = (100.0 + 1000 * k + 10 * y + x + 3.0 * (k % 3 == 0)).astype(np.float32)
data[:, 0, 0] = np.nan                     # a NaN spaxel (outside the field)
stat = (0.5 + x + 0 * k + 0 * y).astype(np.float32)
dq = np.zeros((nw, ny, nx), dtype=np.uint16); dq[3, 2, 1] = 40000   # needs BZERO
ph = fits.PrimaryHDU()
ph.header["OBJECT"] = "NGC 0000 astropy test"
ph.header["RA"] = 12.5; ph.header["DEC"] = -30.25
ph.header["HIERARCH ESO DRS MUSE VERSION"] = "2.8.1"
ph.header["LONGSTR"] = "a long string value " * 6
hd = fits.ImageHDU(data, name="DATA")
for kk, v in dict(BUNIT="10**(-20)*erg/s/cm**2/Angstrom", CTYPE1="RA---TAN", CTYPE2="DEC--TAN", CRPIX1=3.0, CRPIX2=2.0,
                  CRVAL1=12.5, CRVAL2=-30.25, CD1_1=-5.5555555555556e-05, CD2_2=5.5555555555556e-05, CTYPE3="AWAV",
                  CUNIT3="Angstrom", CRVAL3=4749.8759765625, CRPIX3=1.0, CD3_3=1.25).items():
    hd.header[kk] = v
tab = fits.BinTableHDU.from_columns([fits.Column(name="A", format="E", array=np.arange(3.0))], name="EXTRA")
hs = fits.ImageHDU(stat, name="STAT")
hq = fits.ImageHDU(dq, name="DQ")
# Written uncompressed, then gzipped with a zero time stamp so that the bytes are reproducible.
import gzip, io
buf = io.BytesIO(); fits.HDUList([ph, hd, tab, hs, hq]).writeto(buf)
with open("astropy-muse-like.fits.gz", "wb") as f:
    f.write(gzip.compress(buf.getvalue(), mtime=0))
