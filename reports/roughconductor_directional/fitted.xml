<?xml version="1.0" encoding="utf-8"?>
<!-- roughconductor_directional.xml with fitted materials replaced by phongval_phong (classic): floor_white, gold -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="path">
        <integer name="max_depth" value="2" />
    </integrator>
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
        <rgb name="k_d" value="0.15915494309189535, 0.15915494309189535, 0.15915494309189535" />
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
    <bsdf type="phongval_phong" id="gold">
        <rgb name="k_d" value="0.12048702277306148, 0.10070481598913021, 0.04197018635849114" />
        <rgb name="k_s" value="1.2239607052881032, 1.0029707846833662, 0.4153072863460761" />
        <float name="n" value="10.5873600632225" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="gold" />
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="-0.4, -1, -0.5" />
        <rgb name="irradiance" value="3, 3, 3" />
    </emitter>
    <emitter type="constant" id="sky">
        <rgb name="radiance" value="0.2, 0.2, 0.2" />
    </emitter>
</scene>
