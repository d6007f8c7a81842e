<?xml version="1.0" encoding="utf-8"?>
<!-- plastic_ggx_a0.15.xml with fitted materials replaced by phongval_phong (classic): floor_white, plastic -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="direct" />
    <sensor type="perspective">
        <float name="fov" value="40" />
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="phongval_phong" id="floor_white">
        <rgb name="k_d" value="0.15915528879920485, 0.15915528880876503, 0.1591552893729324" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <scale value="6" />
        </transform>
        <ref id="floor_white" />
    </shape>
    <bsdf type="phongval_phong" id="plastic">
        <rgb name="k_d" value="0.07880992682958844, 0.10452252269047642, 0.18175370579312336" />
        <rgb name="k_s" value="0.12731670555464594, 0.12961559126124278, 0.1363188848268472" />
        <float name="n" value="22.517696017519075" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="plastic" />
    </shape>
    <emitter type="spot" id="spot">
        <transform name="to_world">
            <lookat origin="1, 6, 3" target="0, 0.5, 0" />
        </transform>
        <rgb name="intensity" value="120, 120, 120" />
        <float name="cutoff_angle" value="30" />
        <float name="beam_width" value="20" />
    </emitter>
</scene>
