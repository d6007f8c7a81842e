"""An interactive, self-contained image comparison for report pages: reference, Phong and residual, a wipe slider
between reference and Phong, and an exposure control, on the images' linear radiance.

The linear images travel as RGBE (Ward's shared-exponent encoding, as in Radiance .hdr files: 8-bit mantissas
and one 8-bit exponent per pixel, relative error below 2^-8), so exposure changes are exact in the browser and a
320x240 image costs tens of kilobytes, not the megabyte of a float32 array. Each is an opaque RGB PNG twice the
image's height: the mantissas on top, the exponent (in all three channels) below. Not RGBA: a canvas stores
premultiplied alpha, which would round the mantissas of every pixel whose exponent byte is below 255. The page decodes them
into float arrays once and redraws a canvas on every control change; nothing is fetched.
"""

from __future__ import annotations

import base64
import html
import io
import json

import numpy as np

from ..imageio import material_box

__all__ = ["rgbe_encode", "rgbe_decode", "rgbe_stack", "rgbe_unstack", "png_bytes", "comparison_html",
           "VIEWER_SCRIPT"]


def rgbe_encode(img: np.ndarray) -> np.ndarray:
    """Linear RGB (H, W, 3) float -> RGBE (H, W, 4) uint8. Negative and non-finite values become 0 (the viewer shows
    radiance; the residual view is computed from the two decoded images)."""
    x = np.where(np.isfinite(img), np.maximum(np.asarray(img, np.float64), 0.0), 0.0)
    top = x.max(axis=-1)
    out = np.zeros(x.shape[:2] + (4,), np.uint8)
    nz = top > 1e-32
    mant, expo = np.frexp(top[nz])  # top = mant * 2^expo, mant in [0.5, 1)
    scale = mant * 256.0 / top[nz]
    out[nz, :3] = np.clip(np.floor(x[nz] * scale[:, None]), 0, 255).astype(np.uint8)
    out[nz, 3] = np.clip(expo + 128, 0, 255).astype(np.uint8)
    return out


def rgbe_decode(rgbe: np.ndarray) -> np.ndarray:
    """RGBE (H, W, 4) uint8 -> linear RGB (H, W, 3) float64, as the viewer's script decodes it (pixel centres of
    the mantissa bins: (m + 0.5) 2^(e - 136))."""
    e = rgbe[..., 3].astype(np.int64)
    f = np.where(e > 0, np.ldexp(1.0, e - 136), 0.0)
    return (rgbe[..., :3].astype(np.float64) + 0.5) * f[..., None]


def rgbe_stack(rgbe: np.ndarray) -> np.ndarray:
    """RGBE (H, W, 4) -> the opaque (2H, W, 3) layout the page reads: mantissas above, exponents below."""
    return np.concatenate([rgbe[..., :3], np.repeat(rgbe[..., 3:], 3, axis=-1)], axis=0)


def rgbe_unstack(stacked: np.ndarray) -> np.ndarray:
    """The inverse of rgbe_stack: (2H, W, 3) -> RGBE (H, W, 4)."""
    h = stacked.shape[0] // 2
    return np.concatenate([stacked[:h], stacked[h:, :, :1]], axis=-1)


def png_bytes(pixels: np.ndarray) -> bytes:
    """PNG of an (H, W, 3 or 4) uint8 array (Pillow, which matplotlib brings)."""
    from PIL import Image  # Pillow: imported with the first report, as matplotlib is

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels)).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode()


ZOOMS = (1, 2, 4, 8)  # the viewer's zoom factors over its display width (pixel-exact: nearest neighbour)


def comparison_html(viewer_id: str, reference: np.ndarray, phong: np.ndarray, mask: np.ndarray | None = None,
                    exposure: float = 0.0, width_px: int = 960) -> str:
    """The HTML of one comparison viewer. reference, phong : (H, W, 3) linear radiance; mask : (H, W) bool, the
    material's pixels (outlined in the residual view; None for all), whose bounding box (imageio.material_box) the
    viewer shows; exposure : the starting EV, so that the material's 99.5th percentile maps to white when the caller
    chooses it; width_px : the display width."""
    m = np.ones(reference.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    rows, cols = material_box(m)  # the material's box: the viewer shows the material, not the whole frame
    reference, phong, m = reference[rows, cols], phong[rows, cols], m[rows, cols]
    H, W = reference.shape[:2]
    ref_uri = _data_uri(png_bytes(rgbe_stack(rgbe_encode(reference))))
    ph_uri = _data_uri(png_bytes(rgbe_stack(rgbe_encode(phong))))
    mask_uri = _data_uri(png_bytes(np.repeat((m * 255).astype(np.uint8)[..., None], 3, axis=-1)))
    res = (reference - phong).mean(axis=-1)
    lim = float(np.percentile(np.abs(res[m]), 99)) if m.any() and np.isfinite(res[m]).all() else 1.0
    cfg = {"id": viewer_id, "w": W, "h": H, "ev": round(float(exposure), 2), "lim": lim or 1.0}
    vid = html.escape(viewer_id)
    return (
        f"<div class='pv-viewer' id='{vid}' data-config='{html.escape(json.dumps(cfg))}'>"
        f"<div class='pv-controls'>"
        f"<button type='button' data-mode='reference' class='pv-on'>Reference (Mitsuba)</button>"
        f"<button type='button' data-mode='phong'>Phong fit</button>"
        f"<button type='button' data-mode='residual'>Residual</button>"
        f"<button type='button' data-mode='wipe'>Wipe</button>"
        f"<label>exposure <input type='range' class='pv-ev' min='-10' max='10' step='0.25' value='{cfg['ev']}'>"
        f"<output class='pv-ev-out'>{cfg['ev']:+.2f} EV</output></label>"
        f"<label class='pv-wipe-label'>wipe <input type='range' class='pv-wipe' min='0' max='1' step='0.005' "
        f"value='0.5'></label>"
        f"<label>zoom <select class='pv-zoom'>" + "".join(f"<option value='{z}'>{z}x</option>" for z in ZOOMS)
        + "</select></label></div>"
        f"<div class='pv-wipe-sides' hidden><span>&#9664; reference (Mitsuba)</span><span>Phong fit &#9654;</span>"
        f"</div><div class='pv-frame' style='max-width:100%;overflow:auto'>"
        f"<canvas class='pv-canvas' width='{W}' height='{H}' style='width:{width_px}px;"
        f"image-rendering:pixelated' data-mode='reference' data-width='{width_px}'></canvas></div>"
        f"<div class='pv-bar' hidden><span>{-lim:.3g}</span><span class='pv-bar-ramp'></span><span>+{lim:.3g}</span>"
        f"<span> radiance, reference - Phong (mean of RGB)</span></div>"
        f"<output class='pv-readout'>pixel: move the pointer over the image</output>"
        f"<p class='pv-caption'>The material's bounding box (a 10% margin around it). Reference: Mitsuba's mean "
        f"radiance. Phong: the fitted model in phongval's caster. "
        f"Residual: reference - Phong (mean of RGB), blue negative, red positive, full scale +-{lim:.3g}; the "
        f"material's pixels are outlined. Exposure scales radiance by 2^EV before the sRGB transfer.</p>"
        f"<img class='pv-src' data-role='reference' alt='reference (RGBE)' src='{ref_uri}' hidden>"
        f"<img class='pv-src' data-role='phong' alt='Phong (RGBE)' src='{ph_uri}' hidden>"
        f"<img class='pv-src' data-role='mask' alt='material mask' src='{mask_uri}' hidden></div>")


VIEWER_SCRIPT = """<script>
(function(){
function srgb(v){v=v<=0?0:(v>=1?1:v);return 255*(v<=0.0031308?12.92*v:1.055*Math.pow(v,1/2.4)-0.055);}
function pixels(img,w,h){var c=document.createElement('canvas');c.width=w;c.height=h;var x=c.getContext('2d');
 x.drawImage(img,0,0);return x.getImageData(0,0,w,h).data;}
function rgbe(d,n){var f=new Float32Array(3*n);for(var i=0;i<n;i++){var e=d[4*(i+n)];if(e>0){
 var s=Math.pow(2,e-136);f[3*i]=(d[4*i]+0.5)*s;f[3*i+1]=(d[4*i+1]+0.5)*s;f[3*i+2]=(d[4*i+2]+0.5)*s;}}return f;}
function setup(v){
 var cfg=JSON.parse(v.getAttribute('data-config')),w=cfg.w,h=cfg.h,n=w*h;
 var src={};v.querySelectorAll('img.pv-src').forEach(function(i){src[i.getAttribute('data-role')]=i;});
 var ref=rgbe(pixels(src.reference,w,2*h),n),ph=rgbe(pixels(src.phong,w,2*h),n),mk=pixels(src.mask,w,h);
 var cv=v.querySelector('canvas'),ctx=cv.getContext('2d'),out=ctx.createImageData(w,h),o=out.data;
 var ev=v.querySelector('.pv-ev'),evo=v.querySelector('.pv-ev-out'),wipe=v.querySelector('.pv-wipe');
 var mode='reference';
 function draw(){
  var k=Math.pow(2,parseFloat(ev.value)),cut=Math.round(parseFloat(wipe.value)*w);
  for(var y=0;y<h;y++)for(var x=0;x<w;x++){var p=y*w+x,q=4*p;
   if(mode==='residual'){var r=(ref[3*p]+ref[3*p+1]+ref[3*p+2]-ph[3*p]-ph[3*p+1]-ph[3*p+2])/(3*cfg.lim);
    r=r>1?1:(r<-1?-1:r);var edge=mk[q]>0&&((x>0&&mk[q-4]===0)||(x<w-1&&mk[q+4]===0)||(y>0&&mk[q-4*w]===0)||
     (y<h-1&&mk[q+4*w]===0));
    if(edge){o[q]=o[q+1]=o[q+2]=0;}else if(r>=0){o[q]=255;o[q+1]=o[q+2]=Math.round(255*(1-r));}
    else{o[q+2]=255;o[q]=o[q+1]=Math.round(255*(1+r));}}
   else{var s=(mode==='phong'||(mode==='wipe'&&x>=cut))?ph:ref;
    o[q]=srgb(k*s[3*p]);o[q+1]=srgb(k*s[3*p+1]);o[q+2]=srgb(k*s[3*p+2]);
    if(mode==='wipe'&&x===cut){o[q]=255;o[q+1]=255;o[q+2]=0;}}
   o[q+3]=255;}
  ctx.putImageData(out,0,0);cv.setAttribute('data-mode',mode);evo.textContent=(ev.value>=0?'+':'')+
   parseFloat(ev.value).toFixed(2)+' EV';}
 var bar=v.querySelector('.pv-bar'),sides=v.querySelector('.pv-wipe-sides'),zoom=v.querySelector('.pv-zoom');
 var ro=v.querySelector('.pv-readout');
 function f3(a,p){return '('+[a[3*p],a[3*p+1],a[3*p+2]].map(function(t){return t.toPrecision(4);}).join(', ')+')';}
 function readout(e){var r=cv.getBoundingClientRect(),x=Math.floor((e.clientX-r.left)*w/r.width),
  y=Math.floor((e.clientY-r.top)*h/r.height);if(x<0||y<0||x>=w||y>=h)return;var p=y*w+x;
  var d=(ref[3*p]+ref[3*p+1]+ref[3*p+2]-ph[3*p]-ph[3*p+1]-ph[3*p+2])/3;
  ro.textContent='pixel ('+x+', '+y+'): reference '+f3(ref,p)+', Phong '+f3(ph,p)+', residual '+d.toPrecision(4)+
   (mk[4*p]>0?'':' (not this material)');ro.setAttribute('data-pixel',x+','+y);}
 cv.addEventListener('mousemove',readout);
 zoom.addEventListener('change',function(){cv.style.width=(parseFloat(cv.getAttribute('data-width'))*
  parseFloat(zoom.value))+'px';v.setAttribute('data-zoom',zoom.value);});
 v.querySelectorAll('button[data-mode]').forEach(function(b){b.addEventListener('click',function(){
  mode=b.getAttribute('data-mode');v.querySelectorAll('button[data-mode]').forEach(function(c){
   c.classList.toggle('pv-on',c===b);});bar.hidden=mode!=='residual';sides.hidden=mode!=='wipe';draw();});});
 ev.addEventListener('input',draw);wipe.addEventListener('input',draw);draw();
 v.setAttribute('data-ready','1');}
window.addEventListener('load',function(){document.querySelectorAll('.pv-viewer').forEach(setup);});
})();
</script>"""

VIEWER_STYLE = (".pv-controls{margin:.4em 0}.pv-controls button{margin-right:.3em;padding:3px 10px}"
                ".pv-controls button.pv-on{background:#335;color:#fff}.pv-controls label{margin-left:1em}"
                ".pv-caption{font-size:12px;color:#555}.pv-bar{font-size:12px;margin:.2em 0}.pv-bar-ramp{display:"
                "inline-block;width:240px;height:10px;margin:0 .4em;background:linear-gradient(90deg,#00f,#fff,#f00)}"
                ".pv-wipe-sides{display:flex;justify-content:space-between;max-width:960px;font-size:12px}"
                ".pv-wipe-sides[hidden],.pv-bar[hidden]{display:none}.pv-readout{display:block;font-size:12px;"
                "font-family:monospace;margin:.2em 0}")
__all__ += ["VIEWER_STYLE"]
