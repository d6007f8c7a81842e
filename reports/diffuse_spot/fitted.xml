<?xml version="1.0" encoding="utf-8"?>
<!-- diffuse_spot.xml with fitted materials replaced by phongval_phong (classic): clay, floor_white -->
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
        <rgb name="k_d" value="0.1591512025338979, 0.1591512020698463, 0.15915120314638084" />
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
    <bsdf type="phongval_phong" id="clay">
        <rgb name="k_d" value="0.0636648791179283, 0.19099056718285085, 0.1273281202557291" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="clay" />
    </shape>
    <emitter type="spot" id="spot">
        <transform name="to_world">
            <lookat origin="2, 5, 2" target="0, 0.5, 0" />
        </transform>
        <rgb name="intensity" value="80, 80, 80" />
        <float name="cutoff_angle" value="25" />
        <float name="beam_width" value="15" />
    </emitter>
</scene>
