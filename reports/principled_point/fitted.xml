<?xml version="1.0" encoding="utf-8"?>
<!-- principled_point.xml with fitted materials replaced by phongval_phong (classic): floor_white, principled -->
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
        <rgb name="k_d" value="0.15915539810516127, 0.15915539882247617, 0.159155391618326" />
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
    <bsdf type="phongval_phong" id="principled">
        <rgb name="k_d" value="0.1961274418278265, 0.07464442201991751, 0.05035057755802347" />
        <rgb name="k_s" value="0.7883118468003378, 0.34748612524771416, 0.2595985814094522" />
        <float name="n" value="24.553396725087545" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="principled" />
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="2, 5, 3" />
        <rgb name="intensity" value="40, 40, 40" />
    </emitter>
</scene>
